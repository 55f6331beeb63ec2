# Default parameters of the simulated piezoelectric stick-slip rotary motor (SI units).
# Model values: Table 2 of the paper (../shared/paper), with delta written positive (the paper's
# minus sign is a sign convention: here a rising voltage twists the stator to +theta).
# Floats are written as floats (260.0, not 260) so ROS typed parameters accept them.
/**:
  ros__parameters:
    # --- motor model (piezo_motor_ros.params.MotorParams) ---
    k_theta: 342.7                    # stator torsional stiffness [N·m/rad]
    c_theta: 2.3e-5                   # stator torsional damping [N·m·s/rad]
    i_stator: 2.5e-9                  # stator equivalent moment of inertia I_p [kg·m²]
    i_rotor: 5.3e-9                   # rotor moment of inertia I_s [kg·m²]
    t_static: 2.6e-4                  # maximum static friction torque T_s [N·m]
    t_coulomb: 2.2e-4                 # Coulomb friction torque T_c [N·m]
    sigma0: 260.0                     # LuGre bristle stiffness [N·m/rad]
    sigma1: 0.01                      # LuGre bristle damping [N·m·s/rad]
    viscous: 0.0                      # viscous friction B [N·m·s/rad]
    stribeck_velocity: 0.2            # Stribeck angular velocity [rad/s]
    stribeck_exponent: 2.0            # Stribeck exponent alpha [1]
    delta: 3.72e-4                    # voltage-to-torque coefficient [N·m/V]
    max_voltage: 640.0                # largest allowed drive amplitude [V]
    sigma1_velocity_dependent: false  # sigma1*exp(-(v/v_s)^2) instead of constant [bool]

    # --- sim node ---
    joint_name: piezo_rotor           # JointState joint name [-]
    publish_rate: 500.0               # JointState publish rate [Hz]
    time_mode: wall                   # wall | sim: pace by wall clock or publish /clock [-]
    real_time_factor: 1.0             # simulated seconds per wall second [1]
    max_frequency: 20000.0            # largest allowed drive frequency [Hz]
    dc_slew_rate: 10000.0             # voltage ramp rate for DC moves and stops [V/s]
    load_torque: 0.0                  # load on the rotor, + opposes forward motion [N·m]
    drive:
      amplitude: 0.0                  # initial sawtooth amplitude [V]
      frequency: 0.0                  # initial drive frequency, 0 = DC hold [Hz]
      duty: 0.0                       # fraction of the period taken by the fall [1]
      direction: 1                    # +1 forward, -1 mirrored waveform [-]
      cycles: 0                       # periods per burst, 0 = continuous [count]
    vibrometer:
      sample_rate: 100000.0           # vibrometer sample rate [Hz]
      radius: 0.001                   # radius of the measured spot on the rotor [m]
      noise_density: 0.0              # velocity noise density [(m/s)/sqrt(Hz)]
      bandwidth: 20000.0              # vibrometer low-pass bandwidth [Hz]
      seed: 0                         # seed of the vibrometer noise generator [-]
      oversampling: 8                 # rotor-angle samples per sample (anti-aliasing) [count]
    integrator:
      max_step: 3.0e-6                # largest step of the fast integrator [s]
      torque_step: 4.0e-4             # largest friction-torque change between steps [N·m]
      batch_rate: 100.0               # simulation batches per second (wall timer rate) [Hz]
