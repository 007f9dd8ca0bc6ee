# Published by the `plant` node on /dct/plant/state: PlantState(k) is its state at t_k = k*H (H the
# exchange step), published as soon as the step before it is integrated (PlantState(0) when the
# run starts). Consumed by engine, actuator, TCU and recorder (docs/NODES.md, docs/TCU_CONTRACT.md).
#
# Degrees of freedom, in this order (dof_names carries them too):
#  open synchroniser, 15 DOF:
#   0 engine, 1 flywheel, 2 clutch_drum, 3 gear1, 4 clutch2, 5 gear2, 6 sync2, 7 final_drive,
#   8 shaft1, 9 shaft2, 10 shaft3, 11 shaft4, 12 differential, 13 hub, 14 vehicle
#  closed synchroniser (after lockup), 14 DOF: as above with gear2 and sync2 merged into
#   5 gear2_sync2, and the later ones shifted down by one.
# Angles and speeds are in each element's own coordinate (gear ratios are in config/powertrain.yaml).
# The fixed-size fields come first and the arrays last, so that a consumer reads what it needs at
# fixed offsets of the serialized message (dct_sim/nodes/wire.py).
std_msgs/Header header
uint32 run_id
uint64 step

bool final                    # the run ends with this step: no further PlantState of this run follows

uint8 PHASE_NEUTRAL = 0       # sleeve held by the detent
uint8 PHASE_DETENT = 1        # detent breached, sleeve leaving neutral
uint8 PHASE_FREE_FLY_RING = 2 # free travel to the ring chamfers, viscous cone torque
uint8 PHASE_BLOCKING = 3      # sleeve held by ring chamfers, cone synchronises speeds
uint8 PHASE_UNBLOCKING = 4    # ring turned back, sleeve follows the chamfer rotation
uint8 PHASE_FREE_FLY_HUB = 5  # sleeve slides over the ring to the hub chamfers
uint8 PHASE_INDEXING = 6      # hub chamfers turn the gear into alignment
uint8 PHASE_LOCKED = 7        # sleeve interlocked with the hub: 14 DOF
uint8 phase
bool cone_stuck               # cone clutch in stiction
bool locked                   # synchroniser locked (14 DOF)
uint8 dof_count               # 15 open, 14 closed

float64 sleeve_position_m     # axial sleeve travel from neutral, positive towards the target gear
float64 sleeve_velocity_m_s
float64 sleeve_force_n        # net axial force on the sleeve used by the chamfer/cone laws

# Torques are means over the step that ended at t_k (0 at step 0), on gear2, in its coordinate.
float64 cone_torque_nm        # torque of the cone clutch on gear2 (eq. 4)
float64 chamfer_torque_nm     # torque of the blocking/indexing chamfers (eq. 5), via the ring or hub
float64 sync_torque_nm        # total synchroniser torque on gear2 (the reaction acts on sync2),
                              # including the dog-flank contact torque while locked
float64 slip_speed_rad_s      # gear2 speed - sync2 speed

float64 engine_speed_rad_s    # = speed_rad_s[0], for consumers that need only the engine
float64 engine_crank_angle_rad  # engine angle wrapped to [0, 4*pi)
float64 vehicle_resistance_torque_nm  # eq. 9, at the wheels
float64 lockup_impulse_nm     # on the merge step: |gear2 momentum jump at the merge| / step (not a torque; ~0); else 0
# Maxima over the plant's internal sub-steps of the step that ended at t_k, each over the
# sub-steps in the phase(s) named (dct_sim.physics.plant.STEP_PEAK_OUTPUTS; 0 if none)
float64 step_peak_sync_torque_nm     # |cone + chamfer torque| on gear2, sleeve at the ring (blocking, unblocking)
float64 step_peak_sleeve_force_n     # axial sleeve force (sleeve_force_n), every phase
float64 step_peak_indexing_torque_nm    # |cone + gear-chamfer torque| on gear2 while indexing
float64 step_peak_engagement_torque_nm  # |dog-flank contact torque| on gear2 (locked, in the free play)
float64 step_peak_ring_contact_force_n  # ring-chamfer contact force on the sleeve (blocking, unblocking)
float64 step_peak_hub_contact_force_n   # gear-chamfer contact force on the sleeve (indexing)
float64 step_peak_piston_force_n        # actuator force applied to the sleeve (within the pressure bound)

string[] dof_names
float64[] angle_rad
float64[] speed_rad_s

# Events inside the step that ended at t_k, at the plant's internal resolution (not the exchange
# grid): event_kinds[i] happened at event_times_s[i]. Kinds 0-7: the phase PHASE_* was entered;
# EVENT_CONE_STICK / EVENT_CONE_SLIP: the cone clutch stuck / broke away.
uint8 EVENT_CONE_STICK = 8
uint8 EVENT_CONE_SLIP = 9
float64[] event_times_s
uint8[] event_kinds
