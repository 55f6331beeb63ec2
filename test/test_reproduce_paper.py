"""
Tests of ``reproduce_paper``: every case of the paper in its table, figures, numbers.

The whole command runs once per module (it takes seconds; the issue allows "a few minutes").
"""

import json
import math
from pathlib import Path
import re
import struct

from piezo_motor_ros import paper
from piezo_motor_ros import reproduce_paper as rp
import pytest

PNG_SIGNATURE = b'\x89PNG\r\n\x1a\n'

#: (figure, case) of every row the issue asks for: Figs. 8/9 forward and backward at three
#: voltages, Fig. 10's six duties, Fig. 11's four frequencies, Fig. 14's loads and stall, the
#: stator angle, and the 8 kHz / 640 V / friction x36 speed.
EXPECTED_CASES = (
    [('Figs. 8/9', f'{v} Vpp, 100 Hz, duty {d} % ({name})')
     for name, d in (('forward', 0), ('backward', 100)) for v in (320, 480, 640)]
    + [('Fig. 10', f'480 Vpp, 100 Hz, duty {d} %') for d in (0, 1, 2, 98, 99, 100)]
    + [('Fig. 11', f'480 Vpp, {f} Hz, duty 0 %, t = 5/f') for f in (200, 400, 500, 1000)]
    + [('Fig. 14', f'480 Vpp, 100 Hz, load {m} mg') for m in (0, 200, 500, 700)]
    + [('Fig. 14', '480 Vpp, 100 Hz, duty 0 %'), ('Sec. 4.2', '480 V DC hold'),
       ('Fig. 12', '640 Vpp, 8 kHz, duty 0 %, friction x36')])


def png_size(path):
    """Return (width, height) of a PNG after checking its signature and IHDR chunk."""
    with open(path, 'rb') as fh:
        head = fh.read(24)
    assert head[:8] == PNG_SIGNATURE, f'{path} is not a PNG'
    assert head[12:16] == b'IHDR', f'{path}: first chunk is not IHDR'
    return struct.unpack('>II', head[16:24])


@pytest.fixture(scope='module')
def reproduction(tmp_path_factory):
    """Run ``reproduce_paper --output DIR`` once; return (dir, stderr text, exit status)."""
    import contextlib
    import io

    out = tmp_path_factory.mktemp('paper')
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        status = rp.main(['--output', str(out)])
    return out, err.getvalue(), status


def _table_rows(text):
    rows = []
    for line in text.splitlines():
        if line.startswith('| ') and not line.startswith('| Figure') and '---' not in line:
            rows.append([c.strip() for c in line.strip().strip('|').split('|')])
    return rows


def test_runs_and_reports_progress(reproduction):
    out, err, status = reproduction
    assert status == 0
    lines = [ln for ln in err.splitlines() if ln.startswith('[')]
    total = int(re.match(r'\[\d+/(\d+)\]', lines[0]).group(1))
    # one progress line per task, numbered 1..n
    assert [int(re.match(r'\[(\d+)/', ln).group(1)) for ln in lines] == list(range(1, total + 1))


def test_table_contains_every_case(reproduction):
    out, _, _ = reproduction
    rows = _table_rows((out / rp.TABLE_NAME).read_text(encoding='utf-8'))
    for figure, case in EXPECTED_CASES:
        hits = [r for r in rows if r[0] == figure and r[1].startswith(case)]
        assert len(hits) == 1, f'{figure} / {case}: {len(hits)} rows in the table'
        assert all(len(r) == 10 for r in hits)


def test_table_shows_paper_numbers_beside_ours_with_difference(reproduction):
    out, _, _ = reproduction
    rows = _table_rows((out / rp.TABLE_NAME).read_text(encoding='utf-8'))
    for f, sim in paper.FIG11_SIMULATION_DEG.items():
        row = next(r for r in rows if r[0] == 'Fig. 11' and r[1].startswith(f'480 Vpp, {f:g} Hz'))
        assert float(row[3]) == pytest.approx(sim, rel=1e-3)
        assert float(row[4]) == pytest.approx(paper.FIG11_EXPERIMENT_DEG[f], rel=1e-3)
        ours = float(row[5])
        diff = float(row[6].rstrip(' %'))
        assert diff == pytest.approx(100.0 * (ours - sim) / sim, abs=0.06)
        # the physics core's validation tolerance against the paper's own simulation
        assert abs(diff) < 2.0
    for volts, exp in paper.FIG8_EXPERIMENT_STEP_DEG.items():
        row = next(r for r in rows if r[0] == 'Figs. 8/9' and r[1].startswith(f'{volts:g} Vpp')
                   and 'forward' in r[1])
        assert float(row[4]) == pytest.approx(exp)
        assert row[7].endswith('%') and row[6] == '—'


def test_results_are_physically_consistent(reproduction):
    out, _, _ = reproduction
    rows = json.loads((out / rp.RESULTS_NAME).read_text(encoding='utf-8'))['rows']

    def ours(figure, case):
        return next(r['ours'] for r in rows if r['figure'] == figure
                    and r['case'].startswith(case))

    fwd = [ours('Figs. 8/9', f'{v} Vpp, 100 Hz, duty 0 %') for v in (320, 480, 640)]
    back = [ours('Figs. 8/9', f'{v} Vpp, 100 Hz, duty 100 %') for v in (320, 480, 640)]
    assert fwd[0] < fwd[1] < fwd[2] and all(s > 0 for s in fwd)
    for f, b in zip(fwd, back):
        assert b == pytest.approx(-f, rel=0.02)
    d0 = ours('Fig. 10', '480 Vpp, 100 Hz, duty 0 %')
    for duty in (2, 98):
        assert abs(ours('Fig. 10', f'480 Vpp, 100 Hz, duty {duty} %')) < 0.15 * d0
    # a load that stops the motor lies above the heaviest hung mass the model still lifts
    stall = ours('Fig. 14', '480 Vpp, 100 Hz, duty 0 %')
    loaded = [ours('Fig. 14', f'480 Vpp, 100 Hz, load {m} mg') for m in (0, 200, 500, 700)]
    assert loaded == sorted(loaded, reverse=True)
    assert 0 < stall < 2 * 2.6e-4
    assert ours('Sec. 4.2', '480 V DC hold') == pytest.approx(
        math.degrees(3.72e-4 * 480 / 342.7), rel=0.01)


def test_results_give_every_value_in_si_units_too(reproduction):
    out, _, _ = reproduction
    rows = json.loads((out / rp.RESULTS_NAME).read_text(encoding='utf-8'))['rows']
    assert {r['unit_si'] for r in rows} == {'rad/cycle', 'rad/(cycle V)', 'rad', 'rad/s', 'N·m'}
    by_case = {(r['figure'], r['case']): r for r in rows}
    stator = by_case[('Sec. 4.2', '480 V DC hold (100 ms)')]
    assert stator['unit_si'] == 'rad'
    # first principles: the quasi-static twist delta V / k_theta of Table 2, in rad
    assert stator['ours_si'] == pytest.approx(3.72e-4 * 480 / 342.7, rel=0.01)
    fig11 = by_case[('Fig. 11', '480 Vpp, 200 Hz, duty 0 %, t = 5/f')]
    assert fig11['paper_simulation_si'] == pytest.approx(math.radians(0.128184), rel=1e-12)
    for r in rows:
        for key in ('ours', 'paper_simulation', 'paper_experiment'):
            if r[key] is None:
                assert r[f'{key}_si'] is None
            elif r['unit_si'] in ('rad/s', 'N·m'):
                assert r[f'{key}_si'] == r[key]
            else:
                assert r[f'{key}_si'] == pytest.approx(math.radians(r[key]), rel=1e-12)


def test_figures_are_valid_small_pngs(reproduction):
    out, _, _ = reproduction
    pngs = sorted(out.glob('*.png'))
    assert {p.name for p in pngs} == {'fig08_09_voltage.png', 'fig10_duty.png',
                                      'fig11_frequency.png', 'fig12_speed.png',
                                      'fig14_load.png'}
    for p in pngs:
        width, height = png_size(p)
        assert 300 <= width <= 2000 and 200 <= height <= 2000, (p.name, width, height)
        assert 5_000 < p.stat().st_size < 1_000_000, p.name


def test_bad_params_file_exits_2(tmp_path, capsys):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/**:\n  ros__parameters:\n    k_theta: -1.0\n', encoding='utf-8')
    with pytest.raises(SystemExit) as info:
        rp.main(['--output', str(tmp_path / 'o'), '--params-file', str(bad)])
    assert info.value.code == 2
    assert 'k_theta' in capsys.readouterr().err


def test_max_voltage_below_the_cases_exits_2_before_running(tmp_path, capsys):
    config = Path(__file__).resolve().parents[1] / 'config' / 'motor.yaml'
    low = tmp_path / 'low.yaml'
    low.write_text(config.read_text().replace('max_voltage: 640.0', 'max_voltage: 500.0'))
    assert 'max_voltage: 500.0' in low.read_text()
    with pytest.raises(SystemExit) as info:
        rp.main(['--output', str(tmp_path / 'o'), '--params-file', str(low), '--no-figures'])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert 'max_voltage = 500 V' in err and '>= 640 V' in err
    assert '[1/' not in err


def test_friction_that_x36_puts_out_of_range_exits_2_before_running(tmp_path, capsys):
    # valid as given (simulate runs it), but x36 makes t_static 1.8 N·m, past its 1 N·m
    strong = tmp_path / 'strong.yaml'
    strong.write_text('/**:\n  ros__parameters:\n    t_static: 0.05\n    t_coulomb: 0.04\n',
                      encoding='utf-8')
    with pytest.raises(SystemExit) as info:
        rp.main(['--output', str(tmp_path / 'o'), '--params-file', str(strong), '--no-figures'])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert 't_static = 0.05 N·m and t_coulomb = 0.04 N·m become 1.8 and 1.44 N·m' in err
    assert "'t_static' = 1.8" in err and '<= 1 N·m' in err
    assert '[1/' not in err and not (tmp_path / 'o').exists()


def test_output_that_is_a_file_exits_2(tmp_path, capsys):
    occupied = tmp_path / 'afile'
    occupied.write_text('')
    with pytest.raises(SystemExit) as info:
        rp.main(['--output', str(occupied), '--no-figures'])
    assert info.value.code == 2
    assert f'--output {occupied}' in capsys.readouterr().err


def test_duty_notes_state_the_fraction_of_the_duty_0_step(reproduction):
    # "nearly no motion" at 2 % / 98 % must be quantified, not rounded to 0.0 %
    out, _, _ = reproduction
    rows = json.loads((out / rp.RESULTS_NAME).read_text(encoding='utf-8'))['rows']
    duty = {r['case']: r for r in rows if r['figure'] == 'Fig. 10'}
    d0 = duty['480 Vpp, 100 Hz, duty 0 %']['ours']
    for d in (1, 2, 98, 99):
        row = duty[f'480 Vpp, 100 Hz, duty {d} %']
        stated = float(re.search(r'ours ([-+.\deE]+) % of the duty-0 step', row['note']).group(1))
        assert stated == pytest.approx(100.0 * abs(row['ours']) / abs(d0), rel=0.01), row['note']
