"""
Shared test set-up: ROS isolation, the colcon install of this package, and the no-test guard.

ROS isolation happens when this file is imported, that is before any test module can import
rclpy: the run gets a ROS_DOMAIN_ID of its own (kept if one is set, as scripts/test does) and
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, so parallel runs on one machine never see each other.

Fixtures
--------
ros_domain_id
    The ROS_DOMAIN_ID of this run (int).
rclpy_context
    A private, initialised ``rclpy.Context``, shut down after the test.
colcon_install
    This package built once per session with ``colcon build`` into a temporary folder: a
    `ColconInstall` with the install prefix and the environment of a shell that sourced its
    ``setup.bash``, to start installed executables as ``ros2 run`` would.

"""

import dataclasses
import fcntl
import os
from pathlib import Path
import shutil
import subprocess
import sys
import tempfile

import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent
PACKAGE_NAME = 'piezo_motor_ros'
# Fast DDS maps domain ids to UDP ports; ids above 232 do not fit on Linux.
_MAX_DOMAIN_ID = 232
_COLCON_TIMEOUT_S = 600


def _claim_ros_domain():
    """
    Set ROS_DOMAIN_ID and ROS_AUTOMATIC_DISCOVERY_RANGE for this test process.

    Returns
    -------
    file or None
        The open lock file that reserves the chosen domain for the life of this process
        (None when the domain came from the environment).

    """
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    given = os.environ.get('ROS_DOMAIN_ID', '').strip()
    if given:
        if not given.isdigit() or int(given) > _MAX_DOMAIN_ID:
            raise pytest.UsageError(
                f'ROS_DOMAIN_ID={given!r} is not a valid ROS domain id '
                f'(allowed: an integer in 0..{_MAX_DOMAIN_ID})')
        return None
    # Same lock files as scripts/test, so runs started either way never share a domain.
    start = os.getpid() % 100
    for k in range(100):
        domain = 1 + (start + k) % 100
        path = os.path.join(tempfile.gettempdir(), f'{PACKAGE_NAME}-ros-domain-{domain}.lock')
        lock = open(path, 'w')
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            lock.close()
            continue
        os.environ['ROS_DOMAIN_ID'] = str(domain)
        return lock
    raise pytest.UsageError('every ROS domain 1..100 is held by another test run')


_DOMAIN_LOCK = _claim_ros_domain()
# Set by pytest_sessionfinish for pytest_terminal_summary.
_NO_TEST_RAN = []


def pytest_configure(config):
    """Register the markers the ROS linter tests carry."""
    config.addinivalue_line('markers', 'linter: marks tests that run a linter')
    config.addinivalue_line('markers', 'flake8: marks tests checking for flake8 compliance')
    config.addinivalue_line('markers', 'pep257: marks tests checking for PEP 257 compliance')
    # lark (imported by the ROS wheels' rosidl parser when rclpy loads) uses modules that
    # Python 3.11 deprecates; nothing in this project can act on that warning.
    for module in ('sre_parse', 'sre_constants'):
        config.addinivalue_line(
            'filterwarnings', f"ignore:module '{module}' is deprecated:DeprecationWarning")


def pytest_unconfigure(config):
    """Release this run's ROS domain: its lock file is held open for the whole session."""
    if _DOMAIN_LOCK is not None:
        _DOMAIN_LOCK.close()


def pytest_report_header(config):
    """Show the ROS isolation of this run in pytest's header."""
    return (f"ROS isolation: ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']} "
            f"ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE']}")


def pytest_sessionfinish(session, exitstatus):
    """
    Fail a run in which no test ran.

    pytest fails by itself only when nothing was collected; a run whose every test was
    skipped or deselected would otherwise pass while proving nothing.
    """
    if exitstatus != 0 or session.config.option.collectonly:
        return
    reporter = session.config.pluginmanager.get_plugin('terminalreporter')
    if reporter is None:
        return
    ran = sum(len(reporter.stats.get(key, ()))
              for key in ('passed', 'failed', 'error', 'xfailed', 'xpassed'))
    if ran == 0:
        _NO_TEST_RAN.append(True)
        session.exitstatus = pytest.ExitCode.NO_TESTS_COLLECTED


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    """Say why a run whose collected tests all skipped fails."""
    if _NO_TEST_RAN:
        terminalreporter.write_line(
            'ERROR: no test ran (every collected test was skipped or deselected): '
            'failing the run', red=True)


@pytest.fixture(scope='session')
def ros_domain_id():
    """Return the ROS_DOMAIN_ID of this test run."""
    return int(os.environ['ROS_DOMAIN_ID'])


@pytest.fixture
def rclpy_context():
    """Yield a private, initialised rclpy Context; it is shut down after the test."""
    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)


@dataclasses.dataclass(frozen=True)
class ColconInstall:
    """
    This package as ``colcon build`` installed it.

    Attributes
    ----------
    install_base : Path
        The ``--install-base`` folder (holds ``setup.bash``).
    prefix : Path
        The package's prefix, ``install_base/piezo_motor_ros`` (isolated layout, colcon's
        default): ``lib/piezo_motor_ros`` holds the executables, ``share/piezo_motor_ros``
        the data files.
    env : dict
        The environment of a shell that ran ``source install_base/setup.bash``, plus this
        run's ROS isolation.
    build_output : str
        What ``colcon build`` printed.
    source_litter : tuple
        Build artefacts that appeared in the source tree during the build (should be empty).

    """

    install_base: Path
    prefix: Path
    env: dict
    build_output: str
    source_litter: tuple

    def executable(self, name):
        """Return the path ``ros2 run piezo_motor_ros <name>`` would start."""
        return self.prefix / 'lib' / PACKAGE_NAME / name

    def run(self, name, *args, timeout=60, **kwargs):
        """Run an installed executable to completion (output captured as text)."""
        return subprocess.run(
            [str(self.executable(name)), *args], env=self.env, stdin=subprocess.DEVNULL,
            capture_output=True, text=True, timeout=timeout, **kwargs)

    def popen(self, name, *args, **kwargs):
        """Start an installed executable in the background; the caller ends it."""
        kwargs.setdefault('stdout', subprocess.PIPE)
        kwargs.setdefault('stderr', subprocess.PIPE)
        kwargs.setdefault('text', True)
        return subprocess.Popen(
            [str(self.executable(name)), *args], env=self.env, stdin=subprocess.DEVNULL,
            **kwargs)


def _find_colcon():
    # The colcon of the interpreter running the tests (the venv's on the pip route), else the
    # one on PATH (a ROS machine).
    beside = Path(sys.executable).parent / 'colcon'
    if beside.is_file() and os.access(beside, os.X_OK):
        return str(beside)
    found = shutil.which('colcon')
    if found is None:
        pytest.fail('colcon is not installed (pip route: scripts/test installs it from '
                    'requirements.txt; ROS route: apt install python3-colcon-common-extensions)')
    return found


def _artefacts(root):
    """Names in the source tree that a build would leave behind."""
    names = set()
    for folder in (root, root / PACKAGE_NAME):
        if not folder.is_dir():
            continue
        for entry in folder.iterdir():
            rel = entry.relative_to(root)
            if entry.name in ('build', 'install', 'log') or entry.name.endswith('.egg-info'):
                names.add(str(rel))
            elif folder != root and entry.suffix in ('.so', '.pyd', '.o'):
                names.add(f'{rel} (mtime {entry.stat().st_mtime_ns})')
    return names


def _sourced_env(install_base, base_env):
    # Run the real setup.bash, as README's `source install/setup.bash` does, and read back
    # the environment it leaves.
    out = subprocess.run(
        ['bash', '-c', 'source "$1/setup.bash" >/dev/null && env -0', 'bash', str(install_base)],
        env=base_env, stdin=subprocess.DEVNULL, capture_output=True, timeout=120, check=False)
    if out.returncode != 0:
        pytest.fail(f'sourcing {install_base}/setup.bash failed:\n'
                    f'{out.stderr.decode(errors="replace")}')
    env = {}
    for item in out.stdout.split(b'\0'):
        key, sep, value = item.decode(errors='replace').partition('=')
        if sep:
            env[key] = value
    return env


@pytest.fixture(scope='session')
def colcon_install(tmp_path_factory):
    """Build this package with colcon once per session; return a `ColconInstall`."""
    work = tmp_path_factory.mktemp('colcon')
    env = dict(os.environ)
    # A user's ~/.colcon defaults (say --symlink-install) must not change what is tested.
    env['COLCON_HOME'] = str(work / 'colcon_home')
    env['PYTHONDONTWRITEBYTECODE'] = '1'
    before = _artefacts(REPO_ROOT)
    cmd = [_find_colcon(), '--log-base', str(work / 'log'), 'build',
           '--base-paths', str(REPO_ROOT),
           '--build-base', str(work / 'build'),
           '--install-base', str(work / 'install'),
           '--event-handlers', 'console_direct+']
    proc = subprocess.run(cmd, cwd=work, env=env, stdin=subprocess.DEVNULL,
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                          timeout=_COLCON_TIMEOUT_S, check=False)
    if proc.returncode != 0:
        pytest.fail(f'colcon build failed (exit {proc.returncode}):\n$ {" ".join(cmd)}\n'
                    f'{proc.stdout[-20000:]}')
    litter = tuple(sorted(_artefacts(REPO_ROOT) - before))
    install_base = work / 'install'
    return ColconInstall(
        install_base=install_base, prefix=install_base / PACKAGE_NAME,
        env=_sourced_env(install_base, env), build_output=proc.stdout, source_litter=litter)
