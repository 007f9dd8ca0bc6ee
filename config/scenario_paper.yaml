# The paper's scenario (Section 5.1): 3rd gear engaged, 4th being synchronised.
include:
  powertrain: powertrain.yaml
  synchroniser: synchroniser.yaml
  hydraulics: hydraulics.yaml
  engine: engine.yaml
  vehicle: vehicle.yaml
scenario:
  engine_model: mean                # mean | harmonic (Section 3.4)
  throttle: 0.5                     # 50 % throttle (Section 5.1)
  initial_engine_speed_rad_s: 182.0 # Section 5.1
  initial_wheel_speed_rad_s: 40.0   # Section 5.1; 182/40 = 4.55 is the 3rd-gear overall ratio
  initial_crank_angle_rad: 2.0944  # 120 deg after cylinder-1 firing TDC at t = 0. The paper gives no phase; with the harmonic engine stick-slip before unblocking depends on it (docs/VALIDATION.md sweeps 12 phases over one firing interval); this is one of the phases that shows the paper's Fig. 11
  shift_command_time_s: 0.0         # TCU energises at t = 0; the 50 ms solenoid delay puts actuation at 50 ms (Fig. 6)
  release_after_lockup_s: 0.02      # TCU de-energises 20 ms after lockup (detent holds the sleeve)
  end_time_s: 0.4                   # hard stop
  end_after_lockup_s: 0.05          # or 50 ms after lockup, enough to see post-lockup vibration
  exchange_step_s: 1.0e-3           # coupling (exchange) step between engine, actuator, TCU and plant: every mean-engine event within 0.06 ms of the 1e-5 s monolith, the harmonic engine's within 0.31 ms (its lockup; 0.5 ms keeps both within 0.3 ms at twice the steps): docs/VALIDATION.md section 6; was macro_step_s, still read
  plant_max_sub_step_s: 1.0e-5      # plant internal step where an event falls or the sleeve moves (the paper's maximum step, Section 5.1)
  plant_input_sub_step_s: 1.0e-4    # plant sub-step in quiet phases while the engine torque / piston force tables vary: resolves the harmonic engine's orders (order 12 at 182 rad/s is 350 Hz, 29 steps per period)
  target_gear: 4
