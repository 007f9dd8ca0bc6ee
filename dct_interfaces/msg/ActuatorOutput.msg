# Published by the `actuator` node on /dct/actuator/output, once per lockstep step k, after it
# has received /dct/plant/state and the TCU command for step k. Consumed by the plant.
# The force is the value at t_k. The plant applies, over [t_k, t_k+1),
#   force(v) = piston_force_n + force_velocity_gradient_n_s_m * (v - sleeve_velocity_m_s)
# the quasi-steady sensitivity of the chamber pressures to the sleeve velocity through the orifice
# and leakage flows (coupling with derivatives, as FMI co-simulation masters do). Set the
# gradient to 0 for plain zero-order-hold coupling.
std_msgs/Header header
uint32 run_id
uint64 step

float64 chamber1_pressure_pa  # engage-side chamber (C1 in Fig. 3)
float64 chamber2_pressure_pa  # release-side chamber (C2 in Fig. 3)
float64 supply_pressure_pa    # pressure at the active solenoid outlet after the solenoid delay
float64 exhaust_pressure_pa
float64 piston_force_n        # (p1 - p2) * piston area, positive towards the target gear
float64 force_velocity_gradient_n_s_m # d(force)/d(sleeve velocity), <= 0
float64 sleeve_position_m     # sleeve position the force was computed for (x_k)
float64 sleeve_velocity_m_s   # mean sleeve velocity over [t_k-1, t_k] the pressures were integrated with
bool engage_solenoid_on       # solenoid states after the delay
bool release_solenoid_on

# The TCU command this output applied (a free-running TCU: the latest one held; run_id 0 then).
# command_valid false: no command was ever received (both solenoids off).
bool command_valid
uint32 command_run_id
uint64 command_step
builtin_interfaces/Time command_stamp
# Multi-rate exchange: the piston force predicted over the exchange step at t_k + i*force_table_step_s
# (chambers integrated ahead with the sleeve moving at sleeve_velocity_m_s); the plant interpolates
# in time and corrects it for the sleeve velocity along the orifice law with the gradient
# (docs/SYNCHRONISER.md). Empty: piston_force_n held, corrected linearly as above.
float64 force_table_step_s
float64[] force_table_n
