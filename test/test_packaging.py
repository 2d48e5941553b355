"""The repository builds as a ROS 2 ament_python package and ``ros2 run`` finds its executables.

There is no ``ros2`` CLI on PyPI, so executables are resolved the way ``ros2 run PKG EXE`` does it:
``ament_index_python.get_package_prefix(PKG)`` on ``AMENT_PREFIX_PATH``, then
``<prefix>/lib/PKG/EXE``. Three install modes are covered: ``colcon build`` (with and without
``--symlink-install``), ``pip install .`` into a prefix, and the editable install of ``make test``.
"""

from __future__ import annotations

import ast
import importlib.metadata
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from ament_index_python.packages import get_package_prefix

import crowdnav_dsrnn

REPO = Path(__file__).resolve().parent.parent
ROS_PACKAGES = ("crowdnav_dsrnn", "sim_bridge")
MANIFESTS = {
    "crowdnav_dsrnn": REPO / "package.xml",
    "sim_bridge": REPO / "resource" / "manifests" / "sim_bridge" / "package.xml",
}
# The e-mail pattern catkin_pkg validates; a mismatch silently demotes the build type to plain Python.
EMAIL = re.compile(
    r"^[-a-zA-Z0-9_%+]+(\.[-a-zA-Z0-9_%+]+)*@[-a-zA-Z0-9%]+(\.[-a-zA-Z0-9%]+)*\.[a-zA-Z]{2,}$"
)
# Variables that would let an outer workspace or the source tree leak into the builds under test.
LEAKY_ENV = ("PYTHONPATH", "AMENT_PREFIX_PATH", "COLCON_PREFIX_PATH", "CMAKE_PREFIX_PATH")


def _executables() -> list[tuple[str, str, str]]:
    """The ``EXECUTABLES`` table of setup.py: (ROS package, executable, "module:function")."""
    tree = ast.parse((REPO / "setup.py").read_text(encoding="utf-8"))
    for node in tree.body:
        if isinstance(node, ast.AnnAssign) and getattr(node.target, "id", None) == "EXECUTABLES":
            return ast.literal_eval(node.value)
        if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == "EXECUTABLES"
                                                for t in node.targets):
            return ast.literal_eval(node.value)
    raise AssertionError("setup.py defines no EXECUTABLES table")


EXECUTABLES = _executables()
# The nodes start through their wrappers as `ros2 run` starts them: given an impossible parameter,
# each stops at start-up with exit code 1 and a message naming the problem (no ROS graph needed).
NODE_START_FAILURES = {
    "crowdnav_dsrnn/policy_node": ("model:=/nonexistent/model.pt", "model file not found: /nonexistent/model.pt"),
    # The managed node loads its model at configure: it starts with any model, not with a bad parameter.
    "crowdnav_dsrnn/policy_lifecycle_node": ("max_humans_bytes:=10", "max_humans_bytes must be at least 1024"),
    "crowdnav_dsrnn/localization_node": ("silence_timeout:=-1.0", "silence_timeout must be a positive number"),
    "sim_bridge/crowdsim_node": ("num_episodes:=0", "test cases must lie in 0..999"),
    "crowdnav_dsrnn/perception_node": ("model:=/nonexistent.cfg", "detector model not found: /nonexistent.cfg"),
    "crowdnav_dsrnn/lidar_people_node": ("profile:=velodyne", "unknown lidar 'velodyne'"),
}


def _clean_env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in LEAKY_ENV}
    env.update(extra)
    return env


def _copy_sources(destination: Path) -> Path:
    """A copy of the source tree without build and run outputs, for builds that write next to setup.py."""
    ignore = shutil.ignore_patterns(
        ".git", ".venv", "build", "install", "log", "outputs", "runs", "__pycache__", ".pytest_cache",
        "*.egg-info",
    )
    shutil.copytree(REPO, destination, ignore=ignore)
    return destination


def _resolve(prefix_path: str, monkeypatch: pytest.MonkeyPatch) -> dict[str, Path]:
    """``<prefix>/lib/PKG/EXE`` of every executable, found as ``ros2 run`` finds it."""
    with monkeypatch.context() as patch:
        patch.setenv("AMENT_PREFIX_PATH", prefix_path)
        return {
            f"{package}/{executable}": Path(get_package_prefix(package), "lib", package, executable)
            for package, executable, _ in EXECUTABLES
        }


def _check_executables(executables: dict[str, Path], env: dict[str, str], cwd: Path) -> None:
    """Each executable exists and its target imports; ``crowdnav --help`` and ``version`` run; the
    nodes start (and stop on a bad parameter)."""
    for package, executable, target in EXECUTABLES:
        path = executables[f"{package}/{executable}"]
        assert path.is_file(), f"ros2 run {package} {executable}: {path} is missing"
        assert os.access(path, os.X_OK), f"{path} is not executable"
        module, function = target.split(":")
        check = f"import {module}; assert callable({module}.{function})"
        subprocess.run([sys.executable, "-c", check], env=env, cwd=cwd, check=True, timeout=120)

    crowdnav = str(executables["crowdnav_dsrnn/crowdnav"])
    run = {"env": env, "cwd": cwd, "capture_output": True, "text": True, "timeout": 120}
    shown = subprocess.run([crowdnav, "--help"], **run)
    assert shown.returncode == 0, shown.stderr
    assert "usage:" in shown.stdout and "version" in shown.stdout, shown.stdout
    version = subprocess.run([crowdnav, "version"], **run)
    assert version.returncode == 0, version.stderr
    assert version.stdout.strip() == crowdnav_dsrnn.__version__

    for name, (parameter, message) in NODE_START_FAILURES.items():
        failed = subprocess.run([str(executables[name]), "--ros-args", "-p", parameter], **run)
        assert failed.returncode == 1, f"{name}: {failed.stdout}{failed.stderr}"
        assert message in failed.stderr, f"{name}: {failed.stderr}"


@pytest.mark.parametrize("package", ROS_PACKAGES)
def test_manifest_is_valid_format3_ament_python(package: str) -> None:
    root = ET.parse(MANIFESTS[package]).getroot()
    assert root.tag == "package" and root.get("format") == "3"
    assert root.findtext("name") == package
    assert root.findtext("export/build_type") == "ament_python"
    assert root.findtext("license") == "MIT"
    maintainers = root.findall("maintainer")
    assert maintainers and all(EMAIL.match(m.get("email", "")) for m in maintainers)
    catkin_pkg = pytest.importorskip("catkin_pkg.package")
    # What colcon-ros reads: raises on what would silently demote the build type.
    catkin_pkg.parse_package(MANIFESTS[package].parent, warnings=[])


def test_manifest_declares_runtime_dependencies() -> None:
    root = ET.parse(MANIFESTS["crowdnav_dsrnn"]).getroot()
    exec_depends = {e.text for e in root.findall("exec_depend")}
    for key in ("rclpy", "geometry_msgs", "nav_msgs", "sensor_msgs", "visualization_msgs", "std_msgs",
                "std_srvs", "ament_index_python", "python3-numpy", "python3-yaml", "python3-opencv"):
        assert key in exec_depends
    assert "python3-pytest" in {e.text for e in root.findall("test_depend")}


def test_manifest_declares_every_ros_interface_package_the_code_imports() -> None:
    """Each `from <pkg>.msg/.srv import` in the installed code names an exec_depend (rosdep
    would otherwise leave the package out of a robot's install)."""
    import re

    pattern = re.compile(r"^\s*from ([a-z_]+)\.(?:msg|srv|action) import", re.MULTILINE)
    imported = set()
    for folder in ("crowdnav_dsrnn", "perception", "sim_bridge"):
        for path in (REPO / folder).rglob("*.py"):
            imported |= set(pattern.findall(path.read_text(encoding="utf-8")))
    assert {"geometry_msgs", "rosgraph_msgs", "builtin_interfaces", "rcl_interfaces"} <= imported
    root = ET.parse(MANIFESTS["crowdnav_dsrnn"]).getroot()
    exec_depends = {e.text for e in root.findall("exec_depend")}
    assert sorted(imported - exec_depends) == []


def test_versions_agree() -> None:
    version = ET.parse(MANIFESTS["crowdnav_dsrnn"]).getroot().findtext("version")
    assert crowdnav_dsrnn.__version__ == version
    assert ET.parse(MANIFESTS["sim_bridge"]).getroot().findtext("version") == version


@pytest.fixture(scope="module", params=[False, True], ids=["copy", "symlink-install"])
def colcon_install(request, tmp_path_factory) -> tuple[Path, bool]:
    """``colcon build`` of the repository in a temporary workspace; returns (install base, symlink)."""
    pytest.importorskip("colcon_core")
    symlink = request.param
    workspace = tmp_path_factory.mktemp("colcon_symlink" if symlink else "colcon")
    colcon = [sys.executable, "-c", "import sys; from colcon_core.command import main; sys.exit(main())"]
    env = _clean_env(COLCON_HOME=str(workspace / "colcon_home"))
    global_args = ["--log-base", str(workspace / "log")]

    listed = subprocess.run(
        colcon + global_args + ["list", "--base-paths", str(REPO)],
        env=env, cwd=workspace, capture_output=True, text=True, timeout=300,
    )
    assert listed.returncode == 0, listed.stderr
    assert listed.stdout.split() == ["crowdnav_dsrnn", str(REPO), "(ros.ament_python)"], listed.stdout

    build = colcon + global_args + [
        "build", "--base-paths", str(REPO),
        "--build-base", str(workspace / "build"), "--install-base", str(workspace / "install"),
        "--event-handlers", "console_direct-",
    ]
    if symlink:
        build.append("--symlink-install")
    built = subprocess.run(build, env=env, cwd=workspace, capture_output=True, text=True, timeout=600)
    assert built.returncode == 0, built.stdout + built.stderr
    assert "WARNING" not in built.stderr, built.stderr
    return workspace / "install", symlink


def _sourced_env(install: Path) -> dict[str, str]:
    """The environment after ``source install/setup.bash``, as a user runs ``ros2 run``."""
    dump = subprocess.run(
        ["bash", "-c", f'source "{install}/setup.bash" && env -0'],
        env=_clean_env(), capture_output=True, check=True, timeout=120,
    ).stdout
    return dict(item.split("=", 1) for item in dump.decode().split("\0") if "=" in item)


def test_colcon_install_resolves_like_ros2_run(colcon_install, tmp_path, monkeypatch) -> None:
    install, symlink = colcon_install
    prefix = install / "crowdnav_dsrnn"
    env = _sourced_env(install)
    assert str(prefix) in env["AMENT_PREFIX_PATH"].split(os.pathsep)

    with monkeypatch.context() as patch:
        patch.setenv("AMENT_PREFIX_PATH", env["AMENT_PREFIX_PATH"])
        for package in ROS_PACKAGES:
            assert get_package_prefix(package) == str(prefix)
    for package in ROS_PACKAGES:
        assert (prefix / "share" / "ament_index" / "resource_index" / "packages" / package).is_file()
        assert ET.parse(prefix / "share" / package / "package.xml").getroot().findtext("name") == package
    share = prefix / "share" / "crowdnav_dsrnn"
    for source in [*(REPO / "config").rglob("*.yaml"), *(REPO / "config").glob("*.rviz")]:
        assert (share / "config" / source.relative_to(REPO / "config")).is_file()

    # The Python packages come from this workspace, not from the editable install in the venv.
    imported = subprocess.run(
        [sys.executable, "-c", "import crowdnav_dsrnn, perception, sim_bridge as s; "
         "print('\\n'.join(m.__file__ for m in (crowdnav_dsrnn, perception, s)))"],
        env=env, cwd=tmp_path, capture_output=True, text=True, check=True, timeout=120,
    ).stdout.split()
    assert all(Path(path).is_relative_to(install.parent) for path in imported), imported

    executables = _resolve(env["AMENT_PREFIX_PATH"], monkeypatch)
    assert all(path.is_relative_to(prefix) for path in executables.values())
    _check_executables(executables, env, tmp_path)


def test_launch_files_name_only_what_colcon_installed(colcon_install) -> None:
    """Every node a launch file starts (crowdnav_dsrnn.launch_spec, which `crowdnav graph` reads too)
    has its executable, its package and its parameter file (with the node's section) in install/."""
    import yaml

    from crowdnav_dsrnn.launch_spec import sim_graph, turtlebot_graph

    install, _ = colcon_install
    prefix = install / "crowdnav_dsrnn"
    share = prefix / "share" / "crowdnav_dsrnn"
    for launch in ("sim.launch.py", "turtlebot.launch.py"):
        source = (share / "launch" / launch).read_text(encoding="utf-8")
        compile(source, launch, "exec")
    specs = (sim_graph(False) + sim_graph(True) + sim_graph(lidar=True) + sim_graph(True, lidar=True)
             + turtlebot_graph() + turtlebot_graph(lifecycle=True) + turtlebot_graph(lidar=True))
    assert {s.name for s in specs} == {"crowdsim_node", "localization_node", "perception_node", "policy_node",
                                       "lidar_people_node"}
    for spec in specs:
        assert (prefix / "lib" / spec.package / spec.executable).is_file(), spec
        assert (prefix / "share" / "ament_index" / "resource_index" / "packages" / spec.package).is_file()
        params = yaml.safe_load((share / spec.params_file).read_text(encoding="utf-8"))
        assert "ros__parameters" in params[spec.name], spec
    # The robot's policy parameters name the shipped TurtleBot model and its experiment.
    robot = yaml.safe_load((share / "config" / "turtlebot.yaml").read_text())["policy_node"]["ros__parameters"]
    assert (share / "config" / "experiments" / f"{robot['experiment']}.yaml").is_file()
    if (REPO / "models" / robot["model"]).is_file():
        assert (share / "models" / robot["model"]).is_file()
    # Only the models the nodes and the demo use are installed (setup.py's INSTALLED_MODELS), and
    # lidar_people_node's leg classifier.
    installed = sorted(p.name for p in (share / "models").glob("*.pt"))
    assert installed == sorted(f"{name}.pt" for name in _installed_models())
    assert (share / "models" / "lidar_people_rplidar_a2.json").is_file()


def _installed_models() -> tuple[str, ...]:
    """setup.py's INSTALLED_MODELS, read from its source (setup.py runs setup() when imported)."""
    import ast

    tree = ast.parse((REPO / "setup.py").read_text(encoding="utf-8"))
    for node in tree.body:
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", None) == "INSTALLED_MODELS":
            return ast.literal_eval(node.value)
    raise AssertionError("setup.py has no INSTALLED_MODELS")


def test_the_installed_models_are_the_ones_the_nodes_and_the_demo_use() -> None:
    import yaml

    from crowdnav_dsrnn.paths import DEFAULT_MODEL

    from crowdnav_dsrnn.launch_spec import LIDAR_MODEL

    used = {DEFAULT_MODEL, dict(LIDAR_MODEL)["model"]}  # the lidar model: turtlebot.launch.py lidar:=true
    for name in ("policy_node.yaml", "turtlebot.yaml"):
        params = yaml.safe_load((REPO / "config" / name).read_text(encoding="utf-8"))["policy_node"]["ros__parameters"]
        used.add(params["model"])
    assert sorted(used) == sorted(f"{name}.pt" for name in _installed_models())


def test_pip_install_resolves_like_ros2_run(tmp_path, monkeypatch) -> None:
    """``pip install .`` (a wheel) into a fresh prefix."""
    source = _copy_sources(tmp_path / "src")
    prefix = tmp_path / "prefix"
    # --ignore-installed: otherwise pip uninstalls the venv's editable install of the same name.
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
         "--ignore-installed", "--prefix", str(prefix), str(source)],
        env=_clean_env(), cwd=tmp_path, check=True, timeout=600,
    )
    site_packages = next(prefix.glob("lib/python3*/site-packages"))
    for package in ROS_PACKAGES:
        assert (prefix / "share" / "ament_index" / "resource_index" / "packages" / package).is_file()
    executables = _resolve(str(prefix), monkeypatch)
    assert all(path.is_relative_to(prefix) for path in executables.values())
    _check_executables(executables, _clean_env(PYTHONPATH=str(site_packages)), tmp_path)


def test_editable_install_resolves_like_ros2_run(tmp_path, monkeypatch) -> None:
    """The ``pip install -e .`` of ``make test`` puts the markers and executables in the venv."""
    site_packages = sysconfig.get_path("purelib")
    if not list(importlib.metadata.distributions(name="crowdnav_dsrnn", path=[site_packages])):
        pytest.skip("crowdnav_dsrnn is not installed in this interpreter (run through `make test`)")
    executables = _resolve(sys.prefix, monkeypatch)
    assert all(path.is_relative_to(sys.prefix) for path in executables.values())
    _check_executables(executables, _clean_env(), tmp_path)
