# Published by `sim_clock` (the co-simulation master) on /dct/lockstep/tick: START a run (repeated
# until every participant has started), RESEND (a stalled run: re-publish your latest outputs) or
# STOP. There is no tick per step: participants compute step k when they hold its inputs
# (dct_sim/nodes/protocol.py, docs/NODES.md).
std_msgs/Header header        # stamp = t of `step`
uint32 run_id                 # changes with every new sim_clock run
uint64 step                   # START: 0; RESEND: the plant's last step the master knows of
float64 exchange_step_s       # the exchange step H = t_k+1 - t_k (scenario.exchange_step_s; was macro_step_s)
bool final                    # unused (the plant marks the last PlantState `final`)

# The end condition of the run (dct_sim.cosim.RunClock): the plant marks the last PlantState final.
float64 end_time_s
float64 end_after_lockup_s
uint8 COMMAND_START = 0       # start run_id at step 0 (repeated until every participant has started)
uint8 COMMAND_RESEND = 1      # the run stalled at `step`: re-send your latest outputs
uint8 COMMAND_STOP = 2        # end the run now (failure or interruption; reason in /dct/run/status)
uint8 command
bool realtime                 # pace the exchange steps on the wall clock (HIL)
string[] roster               # participants of the run (node role names)
# The roster's identities, parallel to `roster`: "<publisher GUID prefix, 24 hex digits>/<token>"
# of the process that joined under that name (its JOIN's publisher and `note`). Inputs, heartbeats
# and statuses of the run are taken only from these processes (docs/RELIABILITY.md, "Roster").
string[] roster_ids
# Participants that joined free-running (JOIN with lockstep false: a free-running TCU) and their
# identities, as above: messages with run_id 0 (a free TCU's commands) are taken only from these
# while the run goes on; with none named, from any publisher (docs/TCU_CONTRACT.md).
string[] free_roster
string[] free_roster_ids
