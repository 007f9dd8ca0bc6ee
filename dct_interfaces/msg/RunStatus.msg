# Published by `sim_clock` on /dct/run/status (transient-local, reliable) when the state changes
# and at least every 0.5 s of wall time while running.
std_msgs/Header header        # stamp = simulated time of the last completed step
uint32 run_id
uint64 step
float64 sim_time_s
uint8 STATE_WAITING = 0       # waiting for participants
uint8 STATE_RUNNING = 1
uint8 STATE_DONE = 2
uint8 STATE_FAILED = 3
uint8 state
string reason                 # why the run ended or failed; empty while running
string[] participants         # lockstep participants sim_clock waits for in this run (while waiting: those seen so far)
uint8 phase                   # synchroniser phase (PlantState.PHASE_*) at the last step
uint64 overruns               # real-time mode: steps that finished after their wall deadline
uint64 rejected_messages      # input messages rejected by participants (bad values, stale steps)

# real-time mode: exchange periods that completed after their wall-clock deadline, and lateness
uint64 late_periods
float64 lateness_p50_s
float64 lateness_p99_s
float64 lateness_max_s
string tcu                    # who drove the run: our `tcu`, a foreign lockstep TCU, or free-running
uint64 foreign_messages       # messages from publishers outside the roster, dropped (all participants)
string[] foreign_publishers   # who sent them: "node (topic)"
