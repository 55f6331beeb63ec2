"""
Numbers published in the paper, for comparison with ours.

Source: "A Compact Impact Rotary Motor Based on a Piezoelectric Tube Actuator with Helical
Interdigitated Electrodes" (``shared/paper/impact-rotary-motor-paper.md``). Angles in degrees
as printed; everything else SI. Values read off figures only where the text states them.
"""

#: Fig. 11, simulation: rotor angle [deg] after five cycles at 480 Vpp, duty 0, by frequency [Hz].
FIG11_SIMULATION_DEG = {200.0: 0.128184, 400.0: 0.128185, 500.0: 0.12815, 1000.0: 0.12801}

#: Fig. 11, experiment: rotor angle [deg] after five cycles, same drive.
FIG11_EXPERIMENT_DEG = {200.0: 0.086, 400.0: 0.091, 500.0: 0.115, 1000.0: 0.075}

#: Fig. 8, experiment: mean step [deg/cycle] at 100 Hz, duty 0, by amplitude [V].
FIG8_EXPERIMENT_STEP_DEG = {320.0: 0.008, 480.0: 0.017, 640.0: 0.028}

#: Fig. 10a, experiment: mean step [deg/cycle] at 480 Vpp, 100 Hz, by duty.
FIG10_EXPERIMENT_STEP_DEG = {0.0: 0.017, 0.01: 0.009, 0.02: 0.006}

#: Section 4.2: the stator's quasi-static angle at 480 V [deg] ("nearly 0.03°").
STATOR_ANGLE_480V_DEG = 0.03

#: Section 4.2 / Fig. 12: largest mean speed [rad/s], 640 Vpp, 8 kHz, preload friction 3.6 N.
MAX_SPEED_8KHZ_RAD_S = 2.55

#: Section 4.3 / Fig. 15: stall (largest load) torque [N·m] at 640 Vpp, 8 kHz, 3.6 N preload.
STALL_TORQUE_8KHZ = 0.4e-3

#: Fig. 14: loads hung on the shaft [kg] at 480 Vpp, 100 Hz, 0.1 N friction; ~no motion at 700 mg.
FIG14_LOAD_MASSES_KG = (0.0, 200e-6, 500e-6, 700e-6)

#: The preload that raised the friction force from ~0.1 N to ~3.6 N multiplies the friction
#: torques by this factor (section 4.2, Figs. 12 and 15).
HIGH_PRELOAD_FRICTION_FACTOR = 36.0
