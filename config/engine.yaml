# Section `engine` (dct_sim.physics.engine.EngineParams); docs/ENGINE.md explains both models.
# Engine: 2.0 L in-line four-cylinder turbo-diesel class, as the paper's DCT passenger car.

mean_map:                     # Fig. 5 (a): brake torque, rows = throttle_grid, columns = speed_grid_rad_s
  speed_grid_rad_s: [80, 100, 130, 160, 182, 210, 250, 300, 350, 400, 450, 500]  # ~760..4800 rpm, idle to governor; 182 rad/s (Section 5.1) is a node
  throttle_grid: [0.0, 0.1, 0.25, 0.5, 0.75, 1.0]   # 50 % (Section 5.1) is a node; finer at low throttle where the pedal map is steep
  torque_nm:                  # T = Tm + (Tf - Tm)(1 - (1 - u)^2.5), rounded; Tm motoring, Tf full load; see docs/ENGINE.md
    - [-16, -18, -19, -21, -22, -24, -26, -28, -31, -34, -37, -40]  # 0 %: motoring, friction + pumping Tm = -(12 + 0.055 w) Nm (FMEP ~1.0..2.5 bar)
    - [22, 31, 45, 63, 76, 75, 73, 67, 57, 45, 31, 4]                # 10 %
    - [69, 89, 124, 164, 194, 194, 193, 184, 164, 140, 113, 58]      # 25 %
    - [121, 153, 211, 276, 326, 325, 325, 312, 283, 245, 203, 117]   # 50 %: 326 Nm at 182 rad/s pinned (formula 325.4), paper Section 3.4
    - [145, 184, 251, 329, 387, 387, 387, 372, 338, 294, 246, 144]   # 75 %
    - [150, 190, 260, 340, 400, 400, 400, 385, 350, 305, 255, 150]   # 100 %: full load, 400 Nm plateau 182..250 rad/s (1750..2400 rpm), ~125 kW at 400 rad/s

harmonic:                     # Fig. 5 (b): torque over the 720 deg cycle after Taylor (docs/ENGINE.md)
  firing_order: [1, 3, 4, 2]            # in-line four, firing every 180 deg (brief, standard I4)
  bore_m: 0.081                         # 81 mm: 2.0 L four-cylinder diesel (81 x 95.5 mm = 1968 cm3)
  stroke_m: 0.0955                      # 95.5 mm, gives 1968 cm3 with the bore
  conrod_length_m: 0.144                # 144 mm: l/r = 3.0, usual for a long-stroke passenger diesel (estimate)
  compression_ratio: 16.2               # typical of current passenger-car common-rail diesels
  reciprocating_mass_kg: 0.95           # estimate: piston + pin + rings ~0.75 kg, plus ~1/3 of a ~0.65 kg conrod
  rotating_mass_kg: 0.45                # estimate: the other ~2/3 of the conrod at the crank pin; its inertia is in J_e (reported only)
  crankcase_pressure_pa: 101325         # atmospheric under the pistons (ISA sea level)
  intake_pressure_zero_throttle_pa: 100000    # no boost at zero load, ~1 bar at inlet valve closing
  intake_pressure_full_throttle_pa: 250000    # ~2.5 bar absolute boost at full load (typical of a 2.0 L VGT diesel); linear in throttle
  exhaust_to_intake_pressure_ratio: 1.1       # turbine back pressure a little above boost: small pumping loss
  polytropic_exponent: 1.35             # effective exponent for compression and expansion with wall heat loss (Heywood, 1.3..1.37)
  combustion_start_deg: -4              # start of heat release 4 deg before firing TDC (pilot + main injection, part load)
  combustion_duration_deg: 60           # 0..99.9 % burnt over 60 deg crank, diesel mixing-controlled burn
  wiebe_efficiency: 6.908               # Wiebe a = ln(1000): 99.9 % burnt at the end of combustion
  wiebe_form: 1.0                       # Wiebe m: early, fast burn typical of diesel (Heywood 0.5..2)
  table_step_deg: 0.25                  # torque tables every 0.25 deg (2880 points): at 182 rad/s the 1e-5 s step moves 0.1 deg

calibration:                  # both models must give the paper's mean torque at the operating point
  speed_rad_s: 182                      # Section 5.1: engine speed at shift start
  throttle: 0.5                         # Section 5.1: throttle angle 50 %
  mean_torque_nm: 326                   # Section 3.4: mean torque of the harmonic model
  tolerance: 0.005                      # 0.5 %: map and harmonic cycle mean must agree with 326 Nm within this
