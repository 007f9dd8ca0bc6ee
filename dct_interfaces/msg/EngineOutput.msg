# Published by the `engine` node on /dct/engine/output, once per lockstep step k,
# after it has received /dct/plant/state for step k. Consumed by the plant.
# header.stamp is the simulated time t_k of the step; frame_id is unused.
std_msgs/Header header
uint32 run_id                 # run this message belongs to (set by sim_clock)
uint64 step                   # lockstep step index k

uint8 MODEL_MEAN = 0          # speed x throttle torque map (Section 3.4, Fig. 5a)
uint8 MODEL_HARMONIC = 1      # piston-firing torque over the 720 deg cycle (Fig. 5b)
uint8 model

float64 torque_nm             # engine torque applied to the engine DOF, held over [t_k, t_k+1)
float64 crank_angle_rad       # crank angle used, wrapped to [0, 4*pi) (one four-stroke cycle)
float64 speed_rad_s           # engine speed used
float64 throttle              # throttle used, 0..1

# Multi-rate exchange: the torque as a function of crank angle over the exchange step. The plant
# evaluates it at its own engine angle in every internal sub-step (linear interpolation, clamped
# to the table); an empty table means torque_nm held over the step.
float64 table_crank_angle_start_rad  # unwrapped engine angle of table_torque_nm[0]
float64 table_crank_angle_step_rad   # spacing of the table, > 0 when the table is not empty
float64[] table_torque_nm
