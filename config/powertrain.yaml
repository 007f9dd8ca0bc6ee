# Powertrain of the paper: Table 1 plus the ratios it does not give. SI units.
# Topology, coordinates, placements and the fit: docs/POWERTRAIN.md.
# Check against Table 2: .venv/bin/dct-sim eigen    Refit: .venv/bin/python tools/fit_powertrain.py
#
# Inertias (kg m^2); each DOF's inertia is built from these in dct_sim/physics/powertrain.py
j_engine_kg_m2: 0.4                     # Table 1, J_e
j_flywheel_kg_m2: 0.2                   # Table 1, J_F
j_clutch_drum_kg_m2: 0.2                # Table 1, J_CD (clutch 1 engaged: lumped with J_C1 in DOF clutch_drum)
j_clutch_pack1_kg_m2: 0.0072            # Table 1, J_C1
j_gear1_kg_m2: 0.005                    # Table 1, J_G1: 3rd gear fixed on input shaft 1 (DOF gear1)
j_pinion1_kg_m2: 0.0006                 # Table 1, J_P1: 3rd-gear partner on output shaft 1, reflected into gear1 with (1/r3)^2
j_sync1_kg_m2: 0.0145                   # Table 1, J_S1: engaged synchroniser 1 on output shaft 1, reflected with (1/r3)^2
j_clutch_pack2_kg_m2: 0.0125            # Table 1, J_C2: open clutch pack 2 on input shaft 2 (DOF clutch2)
j_gear2_kg_m2: 0.005                    # Table 1, J_G2: 4th idler gear on output shaft 2 (DOF gear2)
j_pinion2_kg_m2: 0.0013                 # Table 1, J_P2: 4th pinion fixed on input shaft 2, reflected into gear2 with r4^2
j_sync2_kg_m2: 0.0094                   # Table 1, J_S2: synchroniser 2 hub + sleeve on output shaft 2 (DOF sync2)
j_final_drive_pinion1_kg_m2: 0.0028     # Table 1, J_FD1: output-shaft-1 pinion, reflected into final_drive with gamma_FD1^2
j_final_drive_pinion2_kg_m2: 0.0009     # Table 1, J_FD2: output-shaft-2 pinion, reflected with gamma_FD2^2
j_final_drive_ring_kg_m2: 0.16          # Table 1, J_FD3: ring gear
j_propshaft_quarter_kg_m2: 0.000655     # fitted to modes 13-15 (uniformly 3.4 % high with 0.0007); Table 1's 0.0007 is this value rounded to 4 decimals
j_differential_kg_m2: 0.16              # Table 1, J_DIFF
j_hub_kg_m2: 0.6992                     # Table 1, J_H per side; the model lumps both hubs (2 J_H)
j_wheel_vehicle_kg_m2: 67.5585          # Table 1, J_T "vehicle + tyre" per side; 2 J_T = 135.1 = 1500 kg x (0.3 m)^2, the whole vehicle
j_vehicle_extra_kg_m2: 0.0              # J_V of the inertia diagonal: 0 because 2 J_T already holds the vehicle mass (any J_V > 0 only lowers the 6 Hz mode further)
#
# Stiffnesses (N m/rad), named by where they sit (docs/POWERTRAIN.md, diagram)
k_engine_flywheel_nm_rad: 95000         # Table 1, K_e: crankshaft, engine - flywheel
k_flywheel_drum_nm_rad: 200000          # Table 1, K_DM: flywheel (dual-mass spring) - clutch drum
k_input_shaft1_nm_rad: 210000           # Table 1, K_C1: input shaft 1, drum - 3rd gear
k_output_shaft1_nm_rad: 560000          # Table 1, K_S1: output shaft 1, on (theta_gear1/r3 - gamma_FD1 theta_final_drive)
k_input_shaft2_nm_rad: 470000           # Table 1's K_S2 value, placed on input shaft 2 (clutch2 - 4th pinion): fitted placement; it puts the freewheeling pair at 1788 Hz (Section 5.1) with r4 = 1.12; 870000 here would need r4 = 0.6
k_output_shaft2_nm_rad: 870000          # Table 1's K_C2 value, placed on output shaft 2 (sync2 - FD pinion 2): the exchange of the two values is the fitted placement, see docs/POWERTRAIN.md
k_final_drive_propshaft_nm_rad: 165000  # Table 1, K_FD3: ring gear - first propshaft quarter
k_propshaft_nm_rad: 165000              # Table 1, K_SH: shaft1-2, 2-3, 3-4 and shaft4 - differential
k_axle_nm_rad: 165000                   # Table 1, K_AX per axle; the two axles act in parallel (2 K_AX)
k_tyre_nm_rad: 20000                    # Table 1, K_T per tyre; the two tyres act in parallel (2 K_T)
#
# Damping (N m s/rad): every damper is relative (none to ground: the rigid-body modes stay free).
# Sized by tools/fit_damping.py against Table 2's damping ratios (all of them are therefore fitted, not
# predicted); C_WC is kept as Table 1 prints it. Table 1's own values are given beside each.
c_flywheel_nm_s_rad: 2.2                # fitted by tools/fit_damping.py to Table 2's damping column (Table 1: 2.0); in parallel with K_DM (across K_e it would damp the 99 Hz mode 8x too much)
c_wet_clutch_drag_nm_s_rad: 0.049       # Table 1, C_WC: viscous drag of open clutch 2, drum - clutch2 (both states)
c_gear1_nm_s_rad: 0.00083               # fitted by tools/fit_damping.py (Table 1: 0.0044); 3rd-gear mesh/bearing losses, in parallel with input shaft 1
c_gear2_nm_s_rad: 0.0093                # fitted by tools/fit_damping.py (Table 1: 0.0052); 4th-gear mesh/bearing losses, in parallel with input shaft 2 (sets the 1788 Hz mode's 0.02 %)
c_final_drive1_nm_s_rad: 0.019          # fitted by tools/fit_damping.py (Table 1: 0.01); final-drive mesh 1, in parallel with output shaft 1
c_final_drive2_nm_s_rad: 0.0013         # fitted by tools/fit_damping.py (Table 1: 0.023, which gives the 1965/1926 Hz modes twice Table 2's 0.01 %); final-drive mesh 2, in parallel with output shaft 2
c_differential_nm_s_rad: 0.13           # fitted by tools/fit_damping.py (Table 1: 0.1); differential losses, in parallel with the axles (one differential: not doubled)
c_propshaft_nm_s_rad: 0.29              # fitted by tools/fit_damping.py (Table 1: 0.25); in parallel with each of the five propshaft springs (K_FD3 and 4 x K_SH)
c_tyre_nm_s_rad: 4.6                    # fitted by tools/fit_damping.py (Table 1: 4.0); per tyre, 2 C_T in parallel with 2 K_T (the 34 Hz hub mode)
#
# Ratios (1): not in the paper; fitted by tools/fit_powertrain.py within typical DCT ranges
ratio_gear3: 1.5                        # r3 = input/output shaft 1 speed; the fit runs to the top of its range 1.2-1.5 (DCT 3rd gears are 1.3-1.6): Table 2 does not fix it (docs/POWERTRAIN.md)
ratio_gear4: 1.124                      # r4 = input/output shaft 2 speed; fitted (range 0.85-1.15); r4/r3 = 0.75
ratio_final_drive1: 3.0333333333          # gamma_FD1 = 4.55 / r3: the scenario's 182/40 rad/s fixes the 3rd-gear overall ratio at 4.55
ratio_final_drive2: 3.351               # gamma_FD2; fitted (range 3-4.5); 4th overall 3.77, a 3rd->4th step of 1.21
