# Physical parameter set of the grasshopper-leg catapult (SI units).
# Group and key names are fixed (docs/physics.md, "Parameters"); every command loads this file.
# Rotor mass and friction are assumed values (no datasheet value was found).
leg:
  projectile_mass: 0.022      # kg, steel ball
  projectile_radius: 0.060    # m, ball position on the leg axis
  arm_inertia: 1.5e-5         # kg m^2, leg about the knee
  theta0: 0.246               # rad, flexed rest angle (hard stop)
  theta_max: 2.35             # rad, mechanical extension limit
flexor:
  l_f: 0.0367                 # m, knee to flexor attachment F on the leg
  gamma_f: 0.0                # rad, angle of F relative to the leg axis
  l_t: 0.062                  # m, knee to lump (pulley) L on the femur
  phi_t: -0.687               # rad, angle of L in the femur frame
  psi_a: 3.14159265           # rad, direction of the line from L to the rotor
extensor:
  l_e: 0.015                  # m, knee to spring attachment E on the leg
  gamma_e: 3.14159265         # rad, angle of E relative to the leg axis (behind the knee)
  a_e: 0.060                  # m, knee to spring anchor A on the femur
  phi_a: 0.0                  # rad, angle of A in the femur frame
  k: 2780.0                   # N/m, spring stiffness
  f_pl: 15.0                  # N, preload
  theta_k: 2.0                # rad, leg angle where the spring reaches its preload length
actuator:
  mass: 0.015                 # kg, rotor mass
  damping: 5.75               # N s/m, viscous damping (back-EMF + mechanics)
  f_max: 3.0                  # N, actuator force limit
friction:
  law: coulomb                # coulomb | stribeck
  coulomb: 2.14               # N, kinetic (Coulomb) friction
  static: 2.85                # N, static (breakaway) friction
  stribeck_velocity: 0.05     # m/s, Stribeck velocity
driver:
  force_constant: 2.5         # N/A, voice-coil force constant
  resistance: 4.5             # ohm, coil resistance
  supply_voltage: 7.4         # V
  pwm_hz: 62500               # Hz, PWM carrier frequency
launcher:                     # the ball's flight (docs/physics.md, "Projectile flight"); optional in a file
  pivot_height: 0.10          # m, knee above the landing plane's reference
  mount_angle: -2.78539816    # rad, femur axis from the world's +x (pi/4 - pi/2 - theta_k: a full stroke leaves at 45 deg)
  landing_height: 0.0         # m, height of the landing plane
  drag_coefficient: 0.47      # 1, sphere (0: no drag)
  air_density: 1.204          # kg/m^3
  projectile_density: 7850.0  # kg/m^3, steel (sets the ball's diameter from its mass)
