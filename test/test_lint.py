"""
The ROS linters over the package, its tests, benchmarks, launch files and setup.py.

ament_flake8 (flake8 with Jazzy's configuration and plugins: max line 99, google import
order, single quotes, builtins, comprehensions, docstrings) and ament_pep257 (the 'ament'
convention), called as `colcon test` calls them on a ROS machine, so both routes agree.
"""

import configparser
import gc
import logging
from pathlib import Path
import warnings

import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent
LINTED = ['piezo_motor_ros', 'test', 'benchmarks', 'launch', 'setup.py']


def _linted_paths():
    return [str(REPO_ROOT / p) for p in LINTED if (REPO_ROOT / p).exists()]


@pytest.mark.linter
@pytest.mark.flake8
def test_flake8(monkeypatch, tmp_path):
    import ament_flake8
    from ament_flake8.main import main_with_errors

    # Jazzy's configuration, run in this process: flake8's worker processes are forks of the
    # test process, which holds rclpy objects of earlier tests (nodes whose constructor
    # raised); a worker that garbage-collects them segfaults, and the pool refills for ever
    config = configparser.ConfigParser()
    config.read(Path(ament_flake8.__file__).parent / 'configuration' / 'ament_flake8.ini')
    config['flake8']['jobs'] = '1'
    serial = tmp_path / 'ament_flake8_serial.ini'
    with open(serial, 'w', encoding='utf-8') as fh:
        config.write(fh)
    gc.collect()
    # ament_flake8 walks its working directory for AMENT_IGNORE markers: give it an empty one
    # rather than the repository with its .venv.
    work = tmp_path / 'cwd'
    work.mkdir()
    monkeypatch.chdir(work)
    with warnings.catch_warnings():
        # flake8-import-order 0.18 imports the deprecated pkg_resources.
        warnings.simplefilter('ignore', DeprecationWarning)
        rc, errors = main_with_errors(argv=['--config', str(serial), *_linted_paths()])
    assert rc == 0, f'ament_flake8 found {len(errors)} error(s):\n' + '\n'.join(errors)


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257(monkeypatch, tmp_path, capsys, caplog):
    from ament_pep257.main import main

    # pydocstyle logs every file at INFO; the findings are what a failure should show.
    caplog.set_level(logging.WARNING, logger='pydocstyle')
    monkeypatch.chdir(tmp_path)
    rc = main(argv=_linted_paths())
    # The findings go to stderr, the list of checked files to stdout.
    report = capsys.readouterr().err
    assert rc == 0, f'ament_pep257 found errors:\n{report}'
