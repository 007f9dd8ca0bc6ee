# Published by the TCU (ours: the `tcu` node; or any foreign controller) on /dct/tcu/command,
# once per lockstep step k after it has received /dct/plant/state for step k, or at any rate
# when the TCU runs outside the lockstep (see docs/TCU_CONTRACT.md). Consumed by the actuator.
# The actuator holds the last valid command; with no command ever received both solenoids stay off.
std_msgs/Header header
uint32 run_id
uint64 step

int8 SHIFT_NONE = 0           # hold: leave the sleeve where it is
int8 SHIFT_ENGAGE = 1         # move the sleeve towards target_gear
int8 SHIFT_DISENGAGE = -1     # move the sleeve back to neutral
int8 shift_direction
uint8 target_gear             # gear being synchronised (4 in the paper's scenario), 0 = none

bool engage_solenoid_on       # solenoid that connects chamber 1 (engage side) to supply
bool release_solenoid_on      # solenoid that connects chamber 2 (release side) to supply
float64 supply_pressure_pa    # commanded supply pressure; 0 or NaN = the configured default
