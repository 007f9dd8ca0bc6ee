# Section `vehicle` (dct_sim.physics.vehicle.VehicleParams): resistance torque, paper eq. 9.
mass_kg: 1501.3                  # M_v = 2 J_T / R_W^2 = 2 x 67.5585 / 0.3^2: Table 1 J_T "vehicle + tyre" is the vehicle mass per driven wheel, and the model puts 2 J_T at the vehicle DOF
frontal_area_m2: 2.2             # A_v: mid-size saloon/estate (1.45 m tall x 1.8 m wide x ~0.85 fill), estimate
drag_coefficient: 0.30           # C_D: mid-size passenger car, typical 0.27..0.32
rolling_resistance_coefficient: 0.012   # C_T: passenger tyres on dry asphalt, typical 0.010..0.015
wheel_radius_m: 0.3              # R_W: rolling radius of a 205/55 R16 (~0.30 m); also fixes M_v above
air_density_kg_m3: 1.225         # rho_air: ISA sea level, 15 C
gravity_m_s2: 9.81               # g: standard gravity (rounded)
road_grade_rad: 0.0              # Section 3.5: road angle of zero degrees, incline load excluded
