# Section `hydraulics` (dct_sim.physics.hydraulics.HydraulicsParams): eqs. 1-2, A.1-A.6.
bulk_modulus_pa: 1.4e9          # beta: the paper's "1400 GPa" is 1000x any oil; 1.4 GPa (1400 MPa) is mineral ATF, so the unit is read as MPa
oil_density_kg_m3: 850.0        # ATF
discharge_coefficient: 0.7      # C_D: sharp-edged orifice 0.6-0.7
piston_diameter_m: 0.020        # D_C: 20 mm piston, 3.1 cm2: ~340 N at 1.1 MPa, a usual DCT shift force
orifice_diameter_m: 0.0035      # D_CV1: solenoid valve orifice, sized for the paper's < 5 ms initial displacement
radial_clearance_m: 1.0e-5      # c_r: 10 um piston clearance (annular leakage)
dead_volume_m3: 5.0e-6          # V_0: each chamber with the sleeve in neutral, 5 cm3 incl. lines
supply_pressure_pa: 1.1e6       # P_syn = 1.1 (MPa) after the solenoid delay; the paper's 1.1e(-t/tau) read as a delayed step
exhaust_pressure_pa: 1.0e4      # P_Exh = 0.01 MPa
solenoid_delay_s: 0.05          # 50 ms solenoid delay (Section 2.2)
transition_pressure_pa: 2.0e3   # orifice law laminar below 2 kPa: numerical regularisation of sqrt(dp), no effect above
sub_step_s: 1.0e-5              # backward-Euler sub-step; the pressure time constant is ~50 us, and the paper used 1e-7 s with ODE45
max_stroke_m: 8.0e-3            # sleeve travel to full engagement (synchroniser.sleeve.engaged_position_m)
