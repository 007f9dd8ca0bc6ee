# Published by `sim_clock` (the co-simulation master) on /dct/lockstep/tick to start step k,
# together with /clock. Every lockstep participant computes step k and answers with
# LockstepAck on /dct/lockstep/ack. The master starts step k+1 only when all have answered.
std_msgs/Header header        # stamp = t_k
uint32 run_id                 # changes with every new sim_clock run
uint64 step
float64 macro_step_s          # t_k+1 - t_k
bool final                    # last step of the run: participants reset after acknowledging it
