# Published by every lockstep participant on /dct/lockstep/ack.
# KIND_JOIN: announces the participant (every 0.2 s while waiting for a run; `note` = its token,
#   `step` = how many of its outputs have not yet matched their readers).
# KIND_ACK: the final step `step` of run `run_id` is done (per-step ACKs count as progress).
# KIND_LEAVE: the participant is shutting down.
std_msgs/Header header
uint32 run_id
uint64 step
string participant            # node role: engine, actuator, plant, tcu, recorder, or a foreign name
uint8 KIND_JOIN = 0
uint8 KIND_ACK = 1
uint8 KIND_LEAVE = 2
uint8 kind
bool lockstep                 # false: a real-time participant the master must not wait for
uint64 rejected_messages      # input messages this participant has rejected in this run so far

# KIND_HEARTBEAT: sent every heartbeat period from a thread of its own, also while the participant
# computes; `step` = the last step whose outputs it has published (0 before the first).
uint8 KIND_HEARTBEAT = 3
uint8 KIND_PROGRESS = 4       # the recorder: every step up to `step` is held (flow control)
# real-time mode (the plant): late exchange periods so far and their lateness
uint64 late_periods
float64 lateness_p50_s
float64 lateness_p99_s
float64 lateness_max_s
uint8 phase                   # the plant: synchroniser phase (PlantState.PHASE_*) at its last step
string note                   # JOIN: a random token of the process (the roster names it); the plant's final ACK: why the run ended
uint64 foreign_messages       # messages of this run from publishers outside the roster, dropped
string foreign_publisher      # the last such publisher: "node (topic)", or its GUID if not in the graph
float64 stepping_wall_s        # the plant's final ACK: wall time from PlantState(0) to the final PlantState
