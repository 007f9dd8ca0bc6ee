# Section `synchroniser` (dct_sim.physics.synchroniser.SynchroniserParams). The paper gives the
# laws (eqs. 4-7) but no geometry; every value here is chosen, with its reason beside it.
# Angles in rad (degrees in the comment). See docs/SYNCHRONISER.md.
cone:
  mean_radius_m: 0.032          # R_C: 32 mm single cone, small-car 4th-gear synchroniser (Socin & Walters: 30-45 mm); with f_C sets the sync time (ring release ~140 ms, Fig. 6)
  cone_angle_rad: 0.1134        # alpha = 6.5 deg, standard cone angle (6-7 deg) avoiding self-locking
  half_generatrix_m: 0.005      # b: 10 mm cone face width
  friction_dynamic: 0.09        # f_C: brass/molybdenum lining in ATF, 0.08-0.12
  friction_static: 0.11         # f_C,S: static a little above dynamic (the stick-slip does not depend on it: docs/VALIDATION.md "Stick-slip")
  oil_viscosity_pa_s: 0.008     # mu: ATF at ~80 C (about 9 cSt at 850 kg/m3)
  oil_film_neutral_m: 2.0e-4    # h with the sleeve in neutral: 0.2 mm ring-to-cone clearance
  oil_film_contact_m: 5.0e-6    # h when the film is squeezed at ring contact: ~ surface roughness, start of dry friction
chamfer:
  pitch_radius_m: 0.040         # R_I: 40 mm, chamfers sit outside the cone (R_I > R_C)
  chamfer_angle_rad: 1.0472     # phi = 60 deg from the torque direction: blocks when f_C R_C/sin(a) > R_I (1-f tan phi)/(f+tan phi)
  friction: 0.10                # f_I: lubricated steel on brass chamfers
  ring_chamfer_depth_m: 0.5e-3  # axial travel while the ring is turned back (unblocking), ~half a 1 mm chamfer
  hub_teeth: 36                 # dog teeth on the gear hub: 10 deg pitch
  hub_gap_half_width_rad: 0.015 # free play of a sleeve tooth in the hub gap (0.86 deg)
  hub_initial_offset_rad: 0.05  # sleeve tooth 2.9 deg off the gap centre at first hub contact: lands on a chamfer flank (indexing happens)
sleeve:
  mass_kg: 0.8                  # m_S: sleeve 0.35 kg + fork, rod and piston 0.45 kg
  detent_preload_n: 20.0        # ball-spring detent holding neutral
  detent_peak_force_n: 60.0     # detent breach force, typical 40-80 N
  detent_peak_position_m: 0.4e-3  # peak of the detent profile
  detent_travel_m: 1.0e-3       # detent released after 1 mm
  ring_contact_position_m: 2.0e-3 # X_0: neutral to ring chamfer contact (1 mm detent + 1 mm free travel)
  hub_contact_position_m: 5.0e-3  # sleeve tooth tips reach the hub chamfer tips
  engaged_position_m: 8.0e-3    # end stop, full engagement
  seal_drag_coulomb_n: 10.0     # F_L: piston and rod seal friction
  seal_drag_viscous_n_s_m: 20.0 # F_L viscous part
  squeeze_film_n_s_m: 150.0     # F_F: squeezing the oil film between ring and cone
  ring_slide_friction: 0.10     # f_R: sleeve sliding over the ring teeth (eq. 7)
contact:                        # penalty contacts of the end of the engagement (docs/SYNCHRONISER.md, "Contacts")
  ring_stiffness_n_m: 5.0e6     # ring seat on the cone in series with the chamfer teeth: brass ring hoop stiffness 2 pi E A / R_C = 2 pi 100 GPa 20 mm2 / 32 mm = 3.9e8 N/m radial, times tan^2(6.5 deg) = 0.013 for the wedge: 5e6 N/m axial (the tooth contact, ~1e8, is far stiffer in series)
  ring_damping_n_s_m: 800.0     # 2 zeta sqrt(k m_S) with zeta = 0.2 (restitution ~0.5: lubricated ring on a lined cone)
  hub_stiffness_n_m: 1.0e8      # steel sleeve teeth on steel gear chamfers: ISO 6336 single-tooth stiffness c' ~ 14 N/(mm um) times ~7 mm of chamfer contact length shared by the teeth in contact
  hub_damping_n_s_m: 1800.0     # 2 zeta sqrt(k m_S) with zeta = 0.1 (restitution ~0.73, oil-lubricated steel impact)
  dog_stiffness_nm_rad: 5.0e5   # dog flanks: c' 14 N/(mm um) x 2 mm engaged width x 12 teeth sharing (a third of 36, pitch errors) = 3.4e8 N/m tangential, x R_I^2 (0.04 m)^2
  dog_damping_nm_s_rad: 8.8     # 2 zeta sqrt(k J_pair) with zeta = 0.1 and J_pair = J_g2 J_s2/(J_g2 + J_s2) = 3.9e-3 kg m2
  seal_coulomb_regularisation_m_s: 1.0e-3  # numerical: seal Coulomb drag ramps to zero below 1 mm/s so the sleeve held on the chamfers does not chatter
  settled_speed_m_s: 0.02       # numerical: blocking steps are taken whole (exact powertrain step; the ring contact, 400 Hz, then has 25 steps a period) once the sleeve moves slower than 20 mm/s, ~5 ms after the ring-contact bump
