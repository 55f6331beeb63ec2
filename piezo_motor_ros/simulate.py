r"""
Headless simulation of the motor from the command line.

Examples::

    ros2 run piezo_motor_ros simulate --amplitude 480 --frequency 200 --cycles 5 --json
    python -m piezo_motor_ros.simulate --amplitude 640 --frequency 8000 --duration 0.02 \\
        --param t_static=9.36e-3 --param t_coulomb=7.92e-3 --output run.csv

The simulated window starts at t = 0 from rest, with 0 V at the start of a period, and ends
at ``--duration`` or, when only ``--cycles N`` is given, at N / f. ``--cycles`` is also the
drive's burst length (N periods, then 0 V). A bad argument exits with status 2 and a message
naming it and its allowed range, before anything is simulated.

A ``--params-file`` sets up the model as ``sim_node`` does from the same file: the model
parameters, and the node keys that shape the model (:data:`NODE_MODEL_OPTIONS`:
``dc_slew_rate``, ``max_frequency``, ``integrator.max_step``, ``integrator.torque_step`` and
``load_torque``, which ``--load-torque`` overrides). The drive is the command line's; the
other node keys (publishing, vibrometer, time mode, start-up drive) do not change the motion.
"""

import argparse
import csv
import json
import math
import os
import sys
import time

import numpy as np

from piezo_motor_ros import experiments
from piezo_motor_ros.drive import DriveCommand, DriveError
from piezo_motor_ros.model import INTEGRATORS, MAX_LOAD_TORQUE, MotorModel
from piezo_motor_ros.node_params import load_sim_node_params, NODE_PARAMETERS, SIM_NODE_NAME
from piezo_motor_ros.params import (default_params, PARAMETER_SPECS, ParameterError,
                                    read_ros_parameters)

#: Evenly spaced samples written by ``--output``; every period start is added to them when
#: there are no more period starts than this, so a file has at most twice as many rows.
MAX_OUTPUT_ROWS = 20001

#: Node keys of a ``--params-file`` that shape the model ``sim_node`` builds: file key ->
#: :class:`MotorModel` keyword (None for the load). They are checked with sim_node's own
#: schema (:data:`node_params.NODE_PARAMETERS`), so a file that sim_node refuses is refused
#: here too.
NODE_MODEL_OPTIONS = {
    'max_frequency': 'max_frequency',
    'dc_slew_rate': 'slew_rate',
    'integrator.max_step': 'max_step',
    'integrator.torque_step': 'torque_step',
    'load_torque': None,
}


class UsageError(Exception):
    """A command-line argument that cannot be used; the message names it."""


def build_parser():
    """
    Build the argument parser of ``simulate``.

    Returns
    -------
    argparse.ArgumentParser
        The parser.

    """
    p = argparse.ArgumentParser(
        prog='simulate',
        description='Simulate the piezo stick-slip rotary motor from rest (SI units).')
    p.add_argument('--amplitude', type=float, required=True,
                   help='sawtooth amplitude (or DC level) [V], 0..max_voltage')
    p.add_argument('--frequency', type=float, required=True,
                   help='sawtooth frequency [Hz], 0 = DC hold at the amplitude')
    p.add_argument('--duty', type=float, default=0.0,
                   help='fraction of the period taken by the fall, 0..1 (0 = forward)')
    p.add_argument('--direction', type=int, default=1, help='+1, or -1 to mirror the waveform')
    p.add_argument('--cycles', type=int, default=None,
                   help='burst length in periods (then 0 V); alone it also sets the duration')
    p.add_argument('--duration', type=float, default=None, help='simulated time [s]')
    p.add_argument('--load-torque', type=float, default=None,
                   help='load on the rotor [N·m], positive opposes forward motion (default: '
                        "the --params-file's load_torque, else 0)")
    p.add_argument('--params-file', default=None,
                   help='ROS params YAML with the model parameters and the sim node keys that '
                        'shape the model: ' + ', '.join(NODE_MODEL_OPTIONS)
                        + ' (default config/motor.yaml)')
    p.add_argument('--param', action='append', default=[], metavar='NAME=VALUE',
                   help='override one model parameter (repeatable); names: '
                        + ', '.join(PARAMETER_SPECS))
    p.add_argument('--integrator', choices=INTEGRATORS, default='fast',
                   help='fast (compiled, default) or reference (scipy, slow)')
    p.add_argument('--output', default=None, help='write the time series to this CSV file')
    p.add_argument('--json', action='store_true', help='print one JSON object')
    return p


def _params(args):
    params = (load_sim_node_params(args.params_file) if args.params_file
              else default_params())
    changes = {}
    for item in args.param:
        name, sep, text = item.partition('=')
        name = name.strip()
        if not sep or name not in PARAMETER_SPECS:
            raise UsageError(f'--param {item!r}: expected NAME=VALUE with NAME one of '
                             f'{", ".join(PARAMETER_SPECS)}')
        if PARAMETER_SPECS[name].type is bool:
            if text.strip().lower() not in ('true', 'false', '1', '0'):
                raise UsageError(f'--param {name}={text!r}: must be true or false')
            changes[name] = text.strip().lower() in ('true', '1')
        else:
            try:
                changes[name] = float(text)
            except ValueError:
                raise UsageError(f'--param {name}={text!r}: not a number') from None
    return params.replace(**changes) if changes else params


def _node_options(args):
    """
    Read the node keys of ``--params-file`` that shape the model, checked as sim_node does.

    Returns
    -------
    tuple
        (:class:`MotorModel` keyword arguments, load torque [N·m] or None); empty and None
        without a file. The shipped defaults are the model's own, so no file means no change.

    """
    if not args.params_file:
        return {}, None
    flat = read_ros_parameters(args.params_file, SIM_NODE_NAME)
    options, load = {}, None
    for key, keyword in NODE_MODEL_OPTIONS.items():
        if key not in flat:
            continue
        try:
            value = NODE_PARAMETERS[key].check(flat[key])
        except ParameterError as exc:
            raise UsageError(f'--params-file {args.params_file}: {exc}') from None
        if keyword is None:
            load = value
        else:
            options[keyword] = value
    return options, load


def _check_dc_burst(args):
    # before the drive's own check, so that the message names the options
    if args.cycles and args.frequency == 0:
        raise UsageError(f'--cycles = {args.cycles}: a burst needs --frequency > 0 '
                         '(a DC hold has no period); for a DC hold leave --cycles out and '
                         'give --duration')


def _window(args, command):
    if args.duration is not None:
        if not (math.isfinite(args.duration) and args.duration > 0):
            raise UsageError(f'--duration = {args.duration!r}: must be a finite time > 0 s')
        return args.duration
    if args.cycles is None or args.cycles == 0:
        raise UsageError('give --duration, or --cycles N > 0 (with --frequency > 0)')
    return args.cycles / command.frequency


def _sample_times(duration, command):
    n = MAX_OUTPUT_ROWS
    times = np.linspace(0.0, duration, n)
    # also every period start, so that steps per cycle can be read off the output (counted
    # before they are built: a long run at a high frequency has billions)
    if command.frequency > 0 and duration * command.frequency <= n:
        starts = np.arange(math.ceil(duration * command.frequency * (1.0 - 1e-12))) \
            / command.frequency
        # a period start that falls on a grid point up to rounding replaces it: kept as two
        # samples 1e-18 s apart they would print as one time twice in the CSV
        near = np.rint(starts * ((n - 1) / duration)).astype(np.int64)
        same = np.abs(times[near] - starts) <= 1e-9 * duration / (n - 1)
        times[near[same]] = starts[same]
        times = np.union1d(times, starts)
    return times


def _check_writable(path):
    """Fail before a long run, not after it, when ``--output`` cannot be written."""
    existed = os.path.exists(path)
    try:
        with open(path, 'a'):
            pass
    except OSError as exc:
        raise UsageError(f'--output {path}: cannot write: {exc.strerror or exc}') from None
    if not existed:
        os.remove(path)


class _Progress:
    """Throttled progress on stderr for runs that take more than a second."""

    def __init__(self, stream):
        self._stream = stream
        self._start = time.monotonic()
        self._last = self._start

    def __call__(self, fraction):
        now = time.monotonic()
        if now - self._start > 1.0 and (now - self._last > 1.0 or fraction >= 1.0):
            self._last = now
            self._stream.write(f'simulate: {100 * fraction:5.1f} % '
                               f'({now - self._start:.1f} s)\n')
            self._stream.flush()


def summarize(run):
    """
    Summarize a run as the JSON object ``simulate --json`` prints.

    Parameters
    ----------
    run : experiments.Run
        The run.

    Returns
    -------
    dict
        ``final_angle_rad``, ``final_angle_deg``, ``mean_velocity_rad_s`` (over the last half),
        ``stator_peak_rad``, ``regime``, ``stuck_fraction``, ``sim_time_s``, ``wall_time_s``,
        ``real_time_factor``, plus integrator counters.

    """
    half = run.t >= 0.5 * run.duration
    t_half, th_half = run.t[half], run.theta_rotor[half]
    if t_half.size >= 2 and t_half[-1] > t_half[0]:
        mean_velocity = float((th_half[-1] - th_half[0]) / (t_half[-1] - t_half[0]))
    else:
        mean_velocity = float('nan')
    rtf = run.real_time_factor
    return {
        'final_angle_rad': run.final_angle,
        'final_angle_deg': math.degrees(run.final_angle),
        'mean_velocity_rad_s': mean_velocity,
        'stator_peak_rad': float(np.max(np.abs(run.theta_stator))),
        'regime': run.regime,
        'stuck_fraction': None if math.isnan(run.stuck_fraction) else run.stuck_fraction,
        'sim_time_s': run.duration,
        'wall_time_s': run.wall_time,
        'real_time_factor': rtf if math.isfinite(rtf) else None,
        'steps': run.stats.get('steps'),
    }


def write_csv(path, run):
    """
    Write the time series of a run as CSV (SI units, named in the header).

    Parameters
    ----------
    path : str
        Output file.
    run : experiments.Run
        The run.

    """
    with open(path, 'w', newline='') as f:
        w = csv.writer(f)
        w.writerow(['t_s', 'voltage_V', 'stator_angle_rad', 'rotor_angle_rad',
                    'rotor_velocity_rad_s', 'friction_torque_Nm'])
        for row in zip(run.t, run.voltage, run.theta_stator, run.theta_rotor,
                       run.omega_rotor, run.friction_torque):
            w.writerow([f'{v:.12g}' for v in row])


def main(argv=None):
    """
    Run the ``simulate`` command.

    Parameters
    ----------
    argv : list of str, optional
        Arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit status: 0 on success, 2 on a bad argument.

    """
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        params = _params(args)
        options, load = _node_options(args)
        if args.load_torque is not None:
            load = args.load_torque
            if not (math.isfinite(load) and abs(load) <= MAX_LOAD_TORQUE):
                raise UsageError(f'--load-torque = {load!r}: must be >= '
                                 f'{-MAX_LOAD_TORQUE:g} and <= {MAX_LOAD_TORQUE:g} N·m')
        load = 0.0 if load is None else load
        # the model experiments.run builds, built here first: everything it refuses (the
        # fast integrator refuses some valid parameters, e.g. sigma1 = 100) is refused with
        # exit 2 before the run, not as a traceback out of it
        model = MotorModel(params, integrator=args.integrator, **options)
        model.load_torque = load
        _check_dc_burst(args)
        command = model.command(DriveCommand(args.amplitude, args.frequency, args.duty,
                                             args.direction, args.cycles or 0))
        duration = _window(args, command)
        if args.output:
            _check_writable(args.output)
    except (UsageError, ParameterError, DriveError, OSError) as exc:
        parser.exit(2, f'simulate: error: {exc}\n')
    if command.ignored_fields:
        fields = ', '.join(f'--{name} {value:g}' for name, value in command.ignored_fields)
        sys.stderr.write(f'simulate: note: {fields}: no effect at --frequency 0 (a DC hold '
                         'has no sawtooth to shape or mirror)\n')
    run = experiments.run(command, duration, _sample_times(duration, command), params,
                          args.integrator, load, progress=_Progress(sys.stderr),
                          model_options=options)
    summary = summarize(run)
    if args.output:
        try:
            write_csv(args.output, run)
        except OSError as exc:
            parser.exit(1, f'simulate: error: --output {args.output}: cannot write: {exc}\n')
        summary['output'] = args.output
    if args.json:
        print(json.dumps(summary))
    else:
        s = summary
        print(f'final rotor angle {s["final_angle_deg"]:.6f} deg '
              f'({s["final_angle_rad"]:.6e} rad) after {duration:g} s; '
              f'mean velocity (last half) {s["mean_velocity_rad_s"]:.4g} rad/s; '
              f'stator peak {s["stator_peak_rad"]:.4e} rad; {s["regime"]}; '
              f'real-time factor {run.real_time_factor:.3g} ({args.integrator})')
        if args.output:
            print(f'time series written to {args.output}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
