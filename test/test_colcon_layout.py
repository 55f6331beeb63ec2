"""
``colcon build`` of this package gives the layout ``ros2 run`` and ``launch_ros`` look up.

The package is built once per session into a temporary folder (fixture ``colcon_install`` in
conftest.py), then the install is checked against the source: the ament index marker,
package.xml, config and launch files under share/piezo_motor_ros, and every console script of
setup.py as an executable in lib/piezo_motor_ros that starts, from the install, as ``ros2 run``
would start it.
"""

import ast
import configparser
import os
from pathlib import Path
import re
import subprocess
import sys

import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent
PACKAGE_NAME = 'piezo_motor_ros'


def _console_scripts():
    """
    Read the console scripts that setup.py declares, without running it.

    Returns
    -------
    list of tuple
        ``(name, module, function)`` per entry of setup.py's ``CONSOLE_SCRIPTS``.

    """
    tree = ast.parse((REPO_ROOT / 'setup.py').read_text(encoding='utf-8'))
    entries = None
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(
                isinstance(target, ast.Name) and target.id == 'CONSOLE_SCRIPTS'
                for target in node.targets):
            entries = ast.literal_eval(node.value)
    if not entries:
        raise AssertionError('setup.py has no CONSOLE_SCRIPTS list of entry points')
    scripts = []
    for entry in entries:
        name, _, target = (part.strip() for part in entry.partition('='))
        module, _, function = target.partition(':')
        scripts.append((name, module.strip(), function.strip()))
    return scripts


CONSOLE_SCRIPTS = _console_scripts()
SCRIPT_NAMES = [name for name, _, _ in CONSOLE_SCRIPTS]


def _source_files(folder):
    root = REPO_ROOT / folder
    if not root.is_dir():
        return []
    return sorted(p.relative_to(root) for p in root.rglob('*')
                  if p.is_file() and '__pycache__' not in p.parts)


def _site_packages(prefix):
    found = sorted(prefix.glob('lib/python3*/site-packages'))
    assert found, f'no lib/python3*/site-packages under {prefix}'
    return found[0]


def _setup_py_keyword(name):
    tree = ast.parse((REPO_ROOT / 'setup.py').read_text(encoding='utf-8'))
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, 'id', None) == 'setup':
            for keyword in node.keywords:
                if keyword.arg == name:
                    return ast.literal_eval(keyword.value)
    raise AssertionError(f'setup.py passes no literal {name}= to setup()')


def test_package_xml_is_valid_format_3_ament_python():
    from catkin_pkg.package import parse_package

    # parse_package validates the manifest (required tags, dependency syntax).
    package = parse_package(str(REPO_ROOT / 'package.xml'))
    assert package.package_format == 3
    assert package.name == PACKAGE_NAME
    assert package.get_build_type() == 'ament_python'
    assert package.version == _setup_py_keyword('version'), 'package.xml and setup.py versions'
    exec_keys = {dep.name for dep in package.exec_depends}
    assert {'rclpy', 'python3-numpy', 'python3-scipy'} <= exec_keys


#: rosdep keys of the third-party libraries the package imports at run time; rosbags (record,
#: analyze) has only a pip key and is installed from pip on purpose (package.xml says why)
THIRD_PARTY_KEYS = {'numpy': 'python3-numpy', 'scipy': 'python3-scipy', 'yaml': 'python3-yaml',
                    'matplotlib': 'python3-matplotlib', 'rosbags': None}


def _imported_roots(paths):
    roots = set()
    for path in paths:
        for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'))):
            if isinstance(node, ast.Import):
                roots.update(alias.name.split('.')[0] for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                roots.add(node.module.split('.')[0])
    return roots


def test_every_imported_package_is_an_exec_depend():
    from catkin_pkg.package import parse_package

    exec_keys = {dep.name for dep in parse_package(str(REPO_ROOT / 'package.xml')).exec_depends}
    sources = sorted((REPO_ROOT / PACKAGE_NAME).glob('*.py'))
    sources += sorted((REPO_ROOT / 'launch').glob('*.py'))
    roots = _imported_roots(sources) - {PACKAGE_NAME} - set(sys.stdlib_module_names)
    # ROS packages installed here (wheels), plus the launch packages that only a ROS machine has
    index = Path(sys.prefix) / 'share' / 'ament_index' / 'resource_index' / 'packages'
    ros_packages = {p.name for p in index.iterdir()} | {'launch', 'launch_ros'}
    unknown = roots - ros_packages - set(THIRD_PARTY_KEYS)
    assert not unknown, f'imports with no known rosdep key: {sorted(unknown)}'
    wanted = (roots & ros_packages) | {THIRD_PARTY_KEYS[r] for r in roots & set(THIRD_PARTY_KEYS)
                                       if THIRD_PARTY_KEYS[r]}
    assert wanted <= exec_keys, f'imported but not exec_depend: {sorted(wanted - exec_keys)}'


def test_colcon_test_runs_the_pytest_suite(colcon_install):
    # README's ROS route tests with `colcon test`: it must run these pytest tests (one here,
    # as a probe), not fall back to unittest, which finds none and reports success
    from conftest import _find_colcon

    work = colcon_install.install_base.parent
    colcon = _find_colcon()
    probe = 'test_package_xml_is_valid_format_3_ament_python'
    cmd = [colcon, '--log-base', str(work / 'log_test'), 'test', '--base-paths', str(REPO_ROOT),
           '--build-base', str(work / 'build'), '--install-base', str(work / 'install'),
           '--event-handlers', 'console_direct+',
           '--pytest-args', '-k', probe, '-p', 'no:cacheprovider']
    proc = subprocess.run(cmd, cwd=work, env=colcon_install.env, stdin=subprocess.DEVNULL,
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                          timeout=600, check=False)
    assert proc.returncode == 0, proc.stdout[-5000:]
    assert re.search(r'\b1 passed\b', proc.stdout), proc.stdout[-5000:]
    summary = subprocess.run([colcon, 'test-result', '--test-result-base', str(work / 'build')],
                             cwd=work, env=colcon_install.env, stdin=subprocess.DEVNULL,
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                             timeout=120, check=False)
    assert 'Summary: 1 test, 0 errors, 0 failures' in summary.stdout, summary.stdout


def test_colcon_build_leaves_source_tree_clean(colcon_install):
    assert colcon_install.source_litter == (), (
        'colcon build left build artefacts in the source tree: '
        f'{colcon_install.source_litter}')


def test_ament_index_marker_installed(colcon_install):
    marker = (colcon_install.prefix / 'share' / 'ament_index' / 'resource_index' / 'packages'
              / PACKAGE_NAME)
    assert marker.is_file(), f'missing ament index marker {marker}'
    assert marker.stat().st_size == 0


def test_package_xml_installed(colcon_install):
    installed = colcon_install.prefix / 'share' / PACKAGE_NAME / 'package.xml'
    assert installed.is_file(), f'missing {installed}'
    assert installed.read_bytes() == (REPO_ROOT / 'package.xml').read_bytes()


def test_every_config_file_installed(colcon_install):
    files = _source_files('config')
    assert files, 'config/ holds no file (config/motor.yaml expected)'
    share = colcon_install.prefix / 'share' / PACKAGE_NAME / 'config'
    for rel in files:
        installed = share / rel
        assert installed.is_file(), f'config/{rel} is not installed as {installed}'
        assert installed.read_bytes() == (REPO_ROOT / 'config' / rel).read_bytes()


def test_every_launch_file_installed(colcon_install):
    files = [p for p in _source_files('launch') if p.name.endswith('.launch.py')]
    if not files:
        pytest.skip('no launch/*.launch.py in the source tree yet')
    share = colcon_install.prefix / 'share' / PACKAGE_NAME / 'launch'
    for rel in files:
        installed = share / rel
        assert installed.is_file(), f'launch/{rel} is not installed as {installed}'
        assert installed.read_bytes() == (REPO_ROOT / 'launch' / rel).read_bytes()


def test_installed_entry_points_are_setup_py_console_scripts(colcon_install):
    site = _site_packages(colcon_install.prefix)
    infos = sorted(site.glob(f'{PACKAGE_NAME}-*.egg-info/entry_points.txt'))
    assert infos, f'no {PACKAGE_NAME}-*.egg-info/entry_points.txt in {site}'
    parser = configparser.ConfigParser()
    parser.read(infos[0], encoding='utf-8')
    installed = {name: value.strip() for name, value in parser['console_scripts'].items()}
    declared = {name: f'{module}:{function}' for name, module, function in CONSOLE_SCRIPTS}
    assert installed == declared


def test_installed_package_and_extension_are_used(colcon_install):
    # With the install sourced, Python must import the installed copy (with its compiled
    # extension), not the source tree or the editable install of the pip route.
    code = ('import piezo_motor_ros, piezo_motor_ros._stepper as s; '
            'print(piezo_motor_ros.__file__); print(s.__file__)')
    out = subprocess.run([sys.executable, '-c', code], env=colcon_install.env,
                         cwd=colcon_install.install_base, stdin=subprocess.DEVNULL,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    site = _site_packages(colcon_install.prefix).resolve()
    for line in out.stdout.split():
        assert Path(line).resolve().is_relative_to(site), (
            f'{line} is imported instead of the installed copy under {site}')


@pytest.mark.parametrize('name', SCRIPT_NAMES)
def test_executable_installed(colcon_install, name):
    exe = colcon_install.executable(name)
    assert exe.is_file(), f'{name} is not installed as {exe} (where ros2 run looks)'
    assert os.access(exe, os.X_OK), f'{exe} is not executable'
    first = exe.read_text(encoding='utf-8', errors='replace').splitlines()[0]
    assert first.startswith('#!') and 'python' in first, f'{exe} starts with {first!r}'


@pytest.mark.parametrize('name,module,function', CONSOLE_SCRIPTS, ids=SCRIPT_NAMES)
def test_executable_help_from_install(colcon_install, name, module, function):
    source = REPO_ROOT / Path(*module.split('.')).with_suffix('.py')
    assert source.is_file(), (
        f'executable {name!r} is declared in setup.py but its module {module} '
        f'({source.relative_to(REPO_ROOT)}) does not exist yet')
    result = colcon_install.run(name, '--help', cwd=colcon_install.install_base)
    assert result.returncode == 0, (
        f'{colcon_install.executable(name)} --help exited {result.returncode}\n'
        f'stdout:\n{result.stdout}\nstderr:\n{result.stderr}')
    assert 'usage' in result.stdout.lower(), (
        f'{name} --help printed no usage:\n{result.stdout}')
