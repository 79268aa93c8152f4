# AscTec Hummingbird quadrotor, "+" rotor layout (rotor 1 on body +x, 2 on +y, 3 on -x, 4 on -y).
# Source of the numbers: the Hummingbird parameter set published with RotorPy
# (Folk, Paulos, Kumar, "RotorPy", 2023; data only, no code taken), which in turn cites
# system identification of the AscTec Hummingbird at the GRASP lab.
# Units are SI; every field is required.
mass: 0.500                 # [kg]
inertia:                    # [kg m^2], body frame (x forward, z up), must be symmetric positive definite
  - [3.65e-3, 0.0, 0.0]
  - [0.0, 3.68e-3, 0.0]
  - [0.0, 0.0, 7.03e-3]
arm_length: 0.17            # [m] rotor centre to body centre
k_f: 5.57e-6                # [N / (rad/s)^2] rotor thrust coefficient, f_i = k_f w_i^2
k_m: 1.36e-7                # [N m / (rad/s)^2] rotor drag-torque coefficient, tau_i = +-k_m w_i^2
rotor_speed_max: 1500.0     # [rad/s]  -> w^2_max = 2.25e6 (rad/s)^2, ~12.5 N per rotor
body_radius: 0.25           # [m] radius of the sphere that encloses the vehicle, for collision checks
gravity: 9.81               # [m/s^2]
drag_coefficient: 5.0e-3    # [N s^2/m^2] quadratic airspeed drag (RotorPy's c_Dx), used with wind
