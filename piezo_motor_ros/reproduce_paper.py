"""
Reproduce the paper's simulation cases and put its numbers beside ours.

``reproduce_paper --output DIR`` runs, with the fast integrator and the parameters of
Table 2 (or ``--params-file``):

* Figs. 8/9: 320, 480 and 640 Vpp at 100 Hz, forward (duty 0) and backward (duty 1);
* Fig. 10: duties 0, 1, 2, 98, 99 and 100 % at 480 Vpp, 100 Hz;
* Fig. 11: five cycles at 200, 400, 500 and 1000 Hz (480 Vpp, duty 0), angle at t = 5/f;
* Fig. 14: a load sweep at 480 Vpp, 100 Hz, and the stall torque;
* the stator's quasi-static angle at 480 V;
* Fig. 12: mean speed at 640 Vpp, 1-10 kHz, with the friction torques x36 (the 3.6 N preload),
  and Fig. 15's stall torque at 8 kHz;

and writes into DIR the figures (PNG), ``paper_comparison.md`` (the table: the paper's
simulation and experiment where the paper states a number, ours, and the difference) and
``results.json`` (each row as in the table, in the paper's units, and in SI units: ``unit_si``,
``ours_si``, ``paper_simulation_si``, ``paper_experiment_si``). Progress goes to stderr.
"""

import argparse
import dataclasses
import json
import math
import os
import sys
import time

import numpy as np

from piezo_motor_ros import paper
from piezo_motor_ros.drive import DriveCommand
from piezo_motor_ros.experiments import find_stall_torque, measure_step, run
from piezo_motor_ros.node_params import load_sim_node_params
from piezo_motor_ros.params import default_params, ParameterError

#: Radius at which Fig. 14's masses pull on the rotor [m]. The paper hangs them from the shaft
#: "by a thin wire" without giving the radius; we take the shaft's (diameter 2 mm, section 2).
SHAFT_RADIUS = 1.0e-3
#: Standard gravity [m/s²], to turn Fig. 14's masses into load torques.
GRAVITY = 9.80665

#: Cycles measured (after the skipped start-up cycles) for a step at 100 Hz.
STEP_CYCLES = 10
STEP_SKIP = 2

VOLTAGES = (320.0, 480.0, 640.0)
#: Highest drive amplitude of the cases (Figs. 8/9, 12 and 15) [V]: max_voltage must allow it.
HIGHEST_VOLTAGE = 640.0
DUTIES = (0.0, 0.01, 0.02, 0.98, 0.99, 1.0)
FIG11_FREQUENCIES = (200.0, 400.0, 500.0, 1000.0)
FIG12_FREQUENCIES = tuple(1000.0 * k for k in range(1, 11))
#: Simulated time per Fig. 12 point [s] (a fifth of it is the skipped start-up).
FIG12_DURATION = 0.05

TABLE_NAME = 'paper_comparison.md'
RESULTS_NAME = 'results.json'


@dataclasses.dataclass
class Row:
    """
    One line of the comparison table.

    Attributes
    ----------
    figure : str
        Where the case is in the paper (``'Fig. 11'``).
    case : str
        The drive and conditions.
    quantity : str
        What is compared, with its unit.
    ours : float
        Our value.
    paper_simulation, paper_experiment : float or None
        The paper's numbers where it states one.
    regime : str
        Our regime of the run (``''`` when not a run).
    note : str
        Qualitative claims of the paper and how ours compare.

    """

    figure: str
    case: str
    quantity: str
    ours: float
    paper_simulation: object = None
    paper_experiment: object = None
    regime: str = ''
    note: str = ''


def relative_difference(ours, theirs):
    """
    Return ``(ours - theirs) / |theirs|`` in percent, or None without a paper value.

    Parameters
    ----------
    ours, theirs : float or None
        The two values.

    Returns
    -------
    float or None
        The difference [%].

    """
    if theirs is None or ours is None or theirs == 0:
        return None
    return 100.0 * (ours - theirs) / abs(theirs)


class Progress:
    """
    Report finished tasks on a stream, one line each: ``[k/n] label: 0.12 s``.

    Parameters
    ----------
    total : int
        Number of tasks.
    stream : file
        Where to write (stderr by default).

    """

    def __init__(self, total, stream=None):
        self.total = total
        self.done = 0
        self.stream = sys.stderr if stream is None else stream
        self._start = time.perf_counter()

    def task(self, label, func, *args, **kwargs):
        """Run ``func(*args, **kwargs)`` and report it as the next task."""
        start = time.perf_counter()
        result = func(*args, **kwargs)
        self.done += 1
        self.stream.write(f'[{self.done}/{self.total}] {label}: '
                          f'{time.perf_counter() - start:.2f} s\n')
        self.stream.flush()
        return result

    @property
    def elapsed(self):
        """Wall time since creation [s]."""
        return time.perf_counter() - self._start


def _deg(rad):
    return math.degrees(rad)


def _duty_label(duty):
    return f'duty {100.0 * duty:g} %'


# --------------------------------------------------------------------- the cases
def _voltage_cases(params, progress):
    """Figs. 8/9: step per cycle at 100 Hz by voltage, forward and backward."""
    rows, traces = [], {}
    sample = np.linspace(0.0, 0.1, 2001)
    for direction_name, duty in (('forward', 0.0), ('backward', 1.0)):
        for volts in VOLTAGES:
            label = f'Figs. 8/9 {volts:g} Vpp {direction_name}'
            m = progress.task(label, measure_step, volts, 100.0, duty, 1, STEP_CYCLES, STEP_SKIP,
                              params)
            trace = run(DriveCommand(volts, 100.0, duty, 1, 0), 0.1, sample, params)
            traces[(direction_name, volts)] = trace
            experiment = paper.FIG8_EXPERIMENT_STEP_DEG.get(volts) if duty == 0.0 else None
            rows.append(Row('Figs. 8/9', f'{volts:g} Vpp, 100 Hz, {_duty_label(duty)} '
                            f'({direction_name})', 'mean step [deg/cycle]', _deg(m.mean_step),
                            None, experiment, m.regime,
                            f'spread {_deg(m.spread):.2g} deg'))
    forward = [r.ours for r in rows[:3]]
    per_volt = [s / v for s, v in zip(forward, VOLTAGES)]
    spread = 100.0 * (max(per_volt) - min(per_volt)) / np.mean(per_volt)
    rows.append(Row('Fig. 8', 'forward step / voltage, 320-640 Vpp', 'step per volt '
                    '[deg/(cycle V)]', float(np.mean(per_volt)), None, None, '',
                    f'paper: "approximately proportional to the voltage"; ours spread '
                    f'{spread:.1f} % of the mean'))
    for k, volts in enumerate(VOLTAGES):
        back, fwd = rows[3 + k].ours, rows[k].ours
        rows[3 + k].note += f'; mirrors forward within {abs(back + fwd) / abs(fwd) * 100:.2f} %'
    return rows, traces


def _duty_cases(params, progress):
    """Fig. 10: step per cycle at 480 Vpp, 100 Hz by duty."""
    rows, traces, steps = [], {}, {}
    sample = np.linspace(0.0, 0.1, 2001)
    for duty in DUTIES:
        m = progress.task(f'Fig. 10 {_duty_label(duty)}', measure_step, 480.0, 100.0, duty, 1,
                          STEP_CYCLES, STEP_SKIP, params)
        traces[duty] = run(DriveCommand(480.0, 100.0, duty, 1, 0), 0.1, sample, params)
        steps[duty] = m.mean_step
        rows.append(Row('Fig. 10', f'480 Vpp, 100 Hz, {_duty_label(duty)}',
                        'mean step [deg/cycle]', _deg(m.mean_step), None,
                        paper.FIG10_EXPERIMENT_STEP_DEG.get(duty), m.regime))
    for row, duty in zip(rows, DUTIES):
        # significant digits, not decimals: the 2 % step is 0.02 % of the duty-0 one, not 0.0
        ratio = 100.0 * abs(steps[duty]) / abs(steps[0.0])
        if duty in (0.02, 0.98):
            row.note = (f'paper simulation: "nearly no motion"; ours {ratio:.3g} % of the '
                        'duty-0 step')
        elif duty in (0.01, 0.99):
            row.note = f'ours {ratio:.3g} % of the duty-0 step'
        elif duty == 1.0:
            row.note = (f'mirrors duty 0 within '
                        f'{100.0 * abs(steps[1.0] + steps[0.0]) / abs(steps[0.0]):.2f} %')
    return rows, traces


def _frequency_cases(params, progress):
    """Fig. 11: angle after five cycles at 480 Vpp, duty 0."""
    rows, traces = [], {}
    for f in FIG11_FREQUENCIES:
        duration = 5.0 / f
        sample = np.linspace(0.0, duration, 1001)
        r = progress.task(f'Fig. 11 {f:g} Hz', run, DriveCommand(480.0, f, 0.0, 1, 0), duration,
                          sample, params)
        traces[f] = r
        rows.append(Row('Fig. 11', f'480 Vpp, {f:g} Hz, duty 0 %, t = 5/f',
                        'rotor angle [deg]', _deg(r.final_angle),
                        paper.FIG11_SIMULATION_DEG[f], paper.FIG11_EXPERIMENT_DEG[f], r.regime,
                        'paper experiment: stick-slip below 400 Hz, slip-slip above 500 Hz'
                        if f == FIG11_FREQUENCIES[-1] else ''))
    return rows, traces


def load_torque_of_mass(mass):
    """
    Return the load torque of a mass hung from the shaft [N·m].

    Parameters
    ----------
    mass : float
        [kg].

    Returns
    -------
    float
        ``mass * GRAVITY * SHAFT_RADIUS``.

    """
    return mass * GRAVITY * SHAFT_RADIUS


def _load_cases(params, progress):
    """Fig. 14: load sweep at 480 Vpp, 100 Hz, duty 0, and the stall torque."""
    rows, traces = [], {}
    stall = progress.task('Fig. 14 stall torque (bisection)', find_stall_torque, 480.0, 100.0,
                          0.0, params, STEP_CYCLES, STEP_SKIP, 1e-7)
    unloaded = stall.unloaded_step
    sample = np.linspace(0.0, 0.1, 2001)
    for mass in paper.FIG14_LOAD_MASSES_KG:
        load = load_torque_of_mass(mass)
        m = progress.task(f'Fig. 14 load {mass * 1e6:g} mg', measure_step, 480.0, 100.0, 0.0, 1,
                          STEP_CYCLES, STEP_SKIP, params, load_torque=load)
        traces[mass] = run(DriveCommand(480.0, 100.0, 0.0, 1, 0), 0.1, sample, params,
                           load_torque=load)
        note = f'{100.0 * m.mean_step / unloaded:.1f} % of the unloaded step'
        if mass == paper.FIG14_LOAD_MASSES_KG[-1]:
            note += '; paper experiment: "nearly no motion"'
        rows.append(Row('Fig. 14', f'480 Vpp, 100 Hz, load {mass * 1e6:g} mg '
                        f'= {load:.3g} N·m', 'mean step [deg/cycle]', _deg(m.mean_step),
                        None, None, m.regime, note))
    heaviest = load_torque_of_mass(paper.FIG14_LOAD_MASSES_KG[-1])
    rows.append(Row('Fig. 14', '480 Vpp, 100 Hz, duty 0 %', 'stall torque [N·m]',
                    stall.stall_torque, None, None, '',
                    f'paper: nearly no motion at 700 mg (~{heaviest:.3g} N·m at r = '
                    f'{SHAFT_RADIUS * 1e3:g} mm); ours {stall.stall_torque / heaviest:.2f} x '
                    'that'))
    sweep_loads = np.linspace(0.0, 1.25 * stall.stall_torque, 11)
    sweep = [progress.task(f'Fig. 14 sweep {load:.3g} N·m', measure_step, 480.0, 100.0, 0.0, 1,
                           STEP_CYCLES, STEP_SKIP, params, load_torque=load).mean_step
             for load in sweep_loads]
    return rows, traces, (sweep_loads, np.array(sweep), stall)


def _stator_case(params, progress):
    """Stator quasi-static angle at a 480 V DC hold."""
    r = progress.task('stator quasi-static angle at 480 V', run, DriveCommand(480.0, 0.0),
                      0.1, np.array([0.1]), params)
    analytic = params.delta * 480.0 / params.k_theta
    return [Row('Sec. 4.2', '480 V DC hold (100 ms)', 'stator angle [deg]',
                _deg(float(r.theta_stator[-1])), None, paper.STATOR_ANGLE_480V_DEG, '',
                f'paper: "nearly 0.03°"; delta V / k_theta = {_deg(analytic):.5f} deg')]


def high_preload_params(params):
    """
    Return the parameters with the friction torques x36 (section 4.2's 3.6 N preload).

    Parameters
    ----------
    params : MotorParams
        Base parameters.

    Returns
    -------
    MotorParams
        ``t_static`` and ``t_coulomb`` multiplied by ``paper.HIGH_PRELOAD_FRICTION_FACTOR``.

    """
    k = paper.HIGH_PRELOAD_FRICTION_FACTOR
    return params.replace(t_static=k * params.t_static, t_coulomb=k * params.t_coulomb)


def _speed_cases(strong, progress):
    """Fig. 12: mean speed at 640 Vpp, friction x36 (``strong``), by frequency; Fig. 15."""
    speeds, regimes = [], []
    for f in FIG12_FREQUENCIES:
        cycles = int(round(FIG12_DURATION * f))
        m = progress.task(f'Fig. 12 {f / 1000:g} kHz', measure_step, 640.0, f, 0.0, 1,
                          cycles - cycles // 5, cycles // 5, strong)
        speeds.append(m.mean_step * f)
        regimes.append(m.regime)
    k8 = FIG12_FREQUENCIES.index(8000.0)
    rows = [Row('Fig. 12', '640 Vpp, 8 kHz, duty 0 %, friction x36', 'mean speed [rad/s]',
                speeds[k8], None, paper.MAX_SPEED_8KHZ_RAD_S, regimes[k8],
                'paper: speed grows from 1 to 8 kHz; ours: ' + ', '.join(
                    f'{f / 1000:g} kHz {s:.3g}' for f, s in zip(FIG12_FREQUENCIES, speeds)))]
    cycles = int(round(FIG12_DURATION * 8000.0))
    stall = progress.task('Fig. 15 stall torque at 8 kHz', find_stall_torque, 640.0, 8000.0, 0.0,
                          strong, cycles - cycles // 5, cycles // 5, 1e-6)
    note = ('ours does not advance forward at 8 kHz without load, so no stall torque'
            if stall.unloaded_step <= 0.0 else '')
    rows.append(Row('Fig. 15', '640 Vpp, 8 kHz, duty 0 %, friction x36', 'stall torque [N·m]',
                    stall.stall_torque, None, paper.STALL_TORQUE_8KHZ, '', note))
    return rows, (np.array(FIG12_FREQUENCIES), np.array(speeds))


# --------------------------------------------------------------------- output
def _fmt(value, digits=4):
    if value is None:
        return '—'
    if isinstance(value, str):
        return value
    if value == 0 or 1e-3 <= abs(value) < 1e4:
        return f'{value:.{digits}g}'
    return f'{value:.{digits - 1}e}'


def _fmt_pct(value):
    return '—' if value is None else f'{value:+.1f} %'


def markdown_table(rows, header=''):
    """
    Format the comparison as a markdown document.

    Parameters
    ----------
    rows : list of Row
        The cases.
    header : str
        Text put before the table.

    Returns
    -------
    str
        The markdown.

    """
    lines = [header] if header else []
    lines += ['| Figure | Case | Quantity | Paper simulation | Paper experiment | Ours | '
              'Ours vs simulation | Ours vs experiment | Regime (ours) | Note |',
              '|---|---|---|---|---|---|---|---|---|---|']
    for r in rows:
        lines.append('| ' + ' | '.join([
            r.figure, r.case, r.quantity, _fmt(r.paper_simulation), _fmt(r.paper_experiment),
            _fmt(r.ours, 5), _fmt_pct(relative_difference(r.ours, r.paper_simulation)),
            _fmt_pct(relative_difference(r.ours, r.paper_experiment)), r.regime or '—',
            r.note.replace('|', '/') or '']) + ' |')
    return '\n'.join(lines) + '\n'


#: Units of the table (the paper's degrees, to compare with its numbers) -> SI unit and factor.
SI_UNITS = {'deg/cycle': ('rad/cycle', math.pi / 180.0), 'deg': ('rad', math.pi / 180.0),
            'deg/(cycle V)': ('rad/(cycle V)', math.pi / 180.0), 'rad/s': ('rad/s', 1.0),
            'N·m': ('N·m', 1.0)}


def si_values(row):
    """
    Give a row's values in SI units, whatever unit the table shows them in.

    Parameters
    ----------
    row : Row
        A row whose ``quantity`` ends in its unit in brackets (``'mean step [deg/cycle]'``).

    Returns
    -------
    dict
        ``unit_si`` and ``ours_si``, ``paper_simulation_si``, ``paper_experiment_si`` (None
        where the paper states no number).

    """
    unit = row.quantity[row.quantity.rindex('[') + 1:-1]
    name, factor = SI_UNITS[unit]
    return {'unit_si': name, 'ours_si': row.ours * factor,
            **{f'{k}_si': (None if getattr(row, k) is None else getattr(row, k) * factor)
               for k in ('paper_simulation', 'paper_experiment')}}


def _results_json(rows):
    out = []
    for r in rows:
        d = dataclasses.asdict(r)
        d.update(si_values(r))
        d['diff_vs_simulation_pct'] = relative_difference(r.ours, r.paper_simulation)
        d['diff_vs_experiment_pct'] = relative_difference(r.ours, r.paper_experiment)
        out.append(d)
    return out


def _figures(output, data):
    # Imported here so that the table can be produced even where plotting is slow to import.
    from piezo_motor_ros.analyze import new_figure, save_figure

    written = []
    traces = data['voltage']
    fig, axes = new_figure(1, 2, (10.0, 4.0))
    for ax, name in zip(axes, ('forward', 'backward')):
        for volts in VOLTAGES:
            r = traces[(name, volts)]
            ax.plot(r.t, np.degrees(r.theta_rotor), label=f'{volts:g} Vpp')
        ax.set_title(f'({"ab"[name == "backward"]}) {name}, 100 Hz')
    _label(axes, 'Time (s)', 'Rotational angle (°)')
    written.append(save_figure(fig, os.path.join(output, 'fig08_09_voltage.png')))

    traces = data['duty']
    fig, axes = new_figure(1, 2, (10.0, 4.0))
    for ax, duties, title in ((axes[0], DUTIES[:3], '(a) forward'),
                              (axes[1], DUTIES[3:], '(b) backward')):
        for duty in duties:
            ax.plot(traces[duty].t, np.degrees(traces[duty].theta_rotor),
                    label=_duty_label(duty))
        ax.set_title(f'{title}, 480 Vpp, 100 Hz')
    _label(axes, 'Time (s)', 'Rotational angle (°)')
    written.append(save_figure(fig, os.path.join(output, 'fig10_duty.png')))

    traces = data['frequency']
    fig, axes = new_figure(2, 2, (10.0, 7.0))
    for ax, f, letter in zip(axes, FIG11_FREQUENCIES, 'abcd'):
        r = traces[f]
        ax.plot(r.t * 1e3, np.degrees(r.theta_rotor), label='ours')
        ax.plot([5e3 / f], [paper.FIG11_SIMULATION_DEG[f]], 'o', label='paper simulation')
        ax.plot([5e3 / f], [paper.FIG11_EXPERIMENT_DEG[f]], 's', label='paper experiment')
        ax.set_title(f'({letter}) {f:g} Hz')
    _label(axes, 'Time (ms)', 'Rotational angle (°)')
    written.append(save_figure(fig, os.path.join(output, 'fig11_frequency.png')))

    traces = data['load']
    loads, steps, stall = data['load_sweep']
    fig, axes = new_figure(1, 2, (10.0, 4.0))
    for mass in paper.FIG14_LOAD_MASSES_KG:
        r = traces[mass]
        axes[0].plot(r.t, np.degrees(r.theta_rotor), label=f'{mass * 1e6:g} mg')
    axes[0].set_title('(a) 480 Vpp, 100 Hz, under load')
    axes[0].set_xlabel('Time (s)')
    axes[0].set_ylabel('Rotational angle (°)')
    axes[1].plot(loads * 1e6, np.degrees(steps), 'o-', label='mean step')
    axes[1].axvline(stall.stall_torque * 1e6, color='k', ls='--',
                    label=f'stall {stall.stall_torque * 1e6:.3g} µN·m')
    axes[1].axhline(0.0, color='0.6', lw=0.8)
    axes[1].set_title('(b) step per cycle vs load')
    axes[1].set_xlabel('Load torque (µN·m)')
    axes[1].set_ylabel('Step (°/cycle)')
    for ax in axes:
        ax.legend(fontsize=8)
    written.append(save_figure(fig, os.path.join(output, 'fig14_load.png')))

    freqs, speeds = data['speed']
    fig, axes = new_figure(1, 1, (5.5, 4.0))
    axes[0].plot(freqs / 1e3, speeds, 'o-', label='ours (friction x36)')
    axes[0].plot([8.0], [paper.MAX_SPEED_8KHZ_RAD_S], 's', label='paper experiment, 8 kHz')
    axes[0].axhline(0.0, color='0.6', lw=0.8)
    _label(axes, 'Frequency (kHz)', 'Average angular velocity (rad/s)')
    axes[0].set_title('640 Vpp, duty 0 %')
    written.append(save_figure(fig, os.path.join(output, 'fig12_speed.png')))
    return written


def _label(axes, xlabel, ylabel):
    for ax in axes:
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.legend(fontsize=8)


def reproduce(output, params=None, figures=True, stream=None):
    """
    Run every case, write the table, the JSON results and the figures into ``output``.

    Parameters
    ----------
    output : str
        Folder (created if missing).
    params : MotorParams, optional
        Model parameters (default Table 2).
    figures : bool
        Also write the PNG figures.
    stream : file, optional
        Progress stream (stderr by default).

    Returns
    -------
    list of Row
        The table's rows.

    """
    params = default_params() if params is None else params
    if params.max_voltage < HIGHEST_VOLTAGE:
        raise ParameterError('max_voltage', params.max_voltage, f'>= {HIGHEST_VOLTAGE:g} V',
                             f'max_voltage = {params.max_voltage:g} V is below the '
                             f'{HIGHEST_VOLTAGE:g} Vpp the cases drive (Figs. 8/9, 12, 15): '
                             f'must be >= {HIGHEST_VOLTAGE:g} V')
    try:
        strong = high_preload_params(params)
    except ParameterError as exc:
        # found before any case runs: the x36 cases come last, after minutes of work
        k = paper.HIGH_PRELOAD_FRICTION_FACTOR
        raise ParameterError(exc.name, exc.value, exc.allowed,
                             f'Figs. 12 and 15 run with the friction torques x{k:g} (section '
                             f"4.2's 3.6 N preload): t_static = {params.t_static:g} N·m and "
                             f't_coulomb = {params.t_coulomb:g} N·m become '
                             f'{k * params.t_static:g} and {k * params.t_coulomb:g} N·m, and '
                             f'then {exc}') from None
    os.makedirs(output, exist_ok=True)
    n_tasks = (2 * len(VOLTAGES) + len(DUTIES) + len(FIG11_FREQUENCIES) + 1
               + len(paper.FIG14_LOAD_MASSES_KG) + 11 + 1 + len(FIG12_FREQUENCIES) + 1)
    progress = Progress(n_tasks, stream)
    data = {}
    rows, data['voltage'] = _voltage_cases(params, progress)
    more, data['duty'] = _duty_cases(params, progress)
    rows += more
    more, data['frequency'] = _frequency_cases(params, progress)
    rows += more
    more, data['load'], data['load_sweep'] = _load_cases(params, progress)
    rows += more
    rows += _stator_case(params, progress)
    more, data['speed'] = _speed_cases(strong, progress)
    rows += more
    header = ('# Paper reproduction\n\n'
              'Generated by `reproduce_paper` (fast integrator, Table 2 parameters unless a '
              'params file was given). Differences are (ours - paper) / |paper|. "—" where '
              'the paper states no number. Fig. 14 masses are turned into torques at r = '
              f'{SHAFT_RADIUS * 1e3:g} mm (the shaft radius; the paper does not state it). '
              f'Run time {progress.elapsed:.1f} s.\n')
    with open(os.path.join(output, TABLE_NAME), 'w', encoding='utf-8') as fh:
        fh.write(markdown_table(rows, header))
    with open(os.path.join(output, RESULTS_NAME), 'w', encoding='utf-8') as fh:
        json.dump({'rows': _results_json(rows), 'params': params.to_dict(),
                   'shaft_radius_m': SHAFT_RADIUS}, fh, indent=1)
    if figures:
        for path in _figures(output, data):
            (stream or sys.stderr).write(f'wrote {path}\n')
    return rows


def main(argv=None):
    """
    Entry point of the ``reproduce_paper`` executable.

    Parameters
    ----------
    argv : list of str, optional
        Arguments (default ``sys.argv[1:]``); ROS arguments are ignored.

    Returns
    -------
    int
        Exit status.

    """
    argv = sys.argv[1:] if argv is None else list(argv)
    if '--ros-args' in argv:
        argv = argv[:argv.index('--ros-args')]
    parser = argparse.ArgumentParser(
        prog='reproduce_paper', description="Run the paper's simulation cases (Figs. 8-12, "
        '14, 15) with the fast integrator; write figures and a table comparing with the paper.')
    parser.add_argument('--output', required=True, help='output folder (created if missing)')
    parser.add_argument('--params-file', help='ROS params YAML with the model parameters '
                        "(default: config/motor.yaml, the paper's Table 2)")
    parser.add_argument('--no-figures', action='store_true', help='write only the table')
    args = parser.parse_args(argv)
    try:
        params = (load_sim_node_params(args.params_file) if args.params_file
                  else default_params())
    except (OSError, ParameterError, ValueError) as exc:
        parser.exit(2, f'reproduce_paper: error: --params-file {args.params_file}: {exc}\n')
    try:
        reproduce(args.output, params, figures=not args.no_figures)
    except ParameterError as exc:
        parser.exit(2, f'reproduce_paper: error: --params-file {args.params_file}: {exc}\n')
    except OSError as exc:
        parser.exit(2, f'reproduce_paper: error: --output {args.output}: {exc}\n')
    sys.stdout.write(f'wrote {os.path.join(args.output, TABLE_NAME)}\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
