"""Build crowdnav_dsrnn: one Python distribution that installs two ROS 2 packages.

The Python packages ``crowdnav_dsrnn``, ``perception`` and ``sim_bridge`` are installed as usual.
For ROS, the install prefix also gets

- ``share/ament_index/resource_index/packages/{crowdnav_dsrnn,sim_bridge}``: the markers that
  make ``ament_index_python.get_package_prefix`` (and so ``ros2 run``) find both packages;
- ``share/<pkg>/package.xml`` for each package, ``share/crowdnav_dsrnn/config/**.yaml`` (and the
  RViz config ``crowdnav.rviz``) and ``share/crowdnav_dsrnn/models/`` (the checkpoints of
  ``INSTALLED_MODELS``, the ones the nodes and the demo use);
- ``lib/<pkg>/<exe>``: one small executable Python script per entry of ``EXECUTABLES``, which is
  where ``ros2 run PKG EXE`` looks.

The scripts are written at install time (not copied from the source tree) so that their shebang
names the interpreter that ran the build, as setuptools does for console scripts: they then work
without an activated virtual environment. This holds under ``colcon build``,
``colcon build --symlink-install`` and ``pip install [-e] .``.

The package's Python dependencies are deliberately not declared here: pip gets them pinned from
requirements.txt, a ROS installation gets them from package.xml through rosdep. Declaring them would
make ``pip install .`` replace apt-installed ROS modules and pull a CUDA build of torch.
"""

from __future__ import annotations

import os
import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

from setuptools import Distribution, find_packages, setup

# Not resolved: under `colcon build --symlink-install` this is the build directory, where colcon
# mirrors the sources with symlinks and runs setup.py.
HERE = os.path.dirname(os.path.abspath(__file__))

# `ros2 run PKG EXE` runs <prefix>/lib/PKG/EXE, which calls "module:function" and exits with its
# return value. One line per executable.
EXECUTABLES: list[tuple[str, str, str]] = [
    ("crowdnav_dsrnn", "crowdnav", "crowdnav_dsrnn.cli:main"),
    ("crowdnav_dsrnn", "policy_node", "crowdnav_dsrnn.nodes.policy_node:main"),
    ("crowdnav_dsrnn", "policy_lifecycle_node", "crowdnav_dsrnn.nodes.policy_lifecycle_node:main"),
    ("crowdnav_dsrnn", "localization_node", "crowdnav_dsrnn.nodes.localization_node:main"),
    ("sim_bridge", "crowdsim_node", "sim_bridge.crowdsim_node:main"),
    ("crowdnav_dsrnn", "perception_node", "perception.perception_node:main"),
    ("crowdnav_dsrnn", "lidar_people_node", "perception.lidar_people_node:main"),
]

# The models the nodes and the demo use (config/policy_node.yaml, config/turtlebot.yaml, the demo's
# DEFAULT_MODEL; a test checks they are these): the only ones installed. The research CLI finds the
# others in models/ of the source tree (an editable install), with a one-line error where they are absent.
INSTALLED_MODELS = ("dsrnn_fov360_anneal", "dsrnn_turtlebot", "dsrnn_turtlebot_lidar")
INSTALLED_FILES = ("lidar_people_rplidar_a2.json",)
"""Other files of models/ the nodes read: lidar_people_node's shipped leg classifier."""

ROS_PACKAGES = ("crowdnav_dsrnn", "sim_bridge")
PYTHON_PACKAGES = ("crowdnav_dsrnn", "perception", "sim_bridge")


def _package_version() -> str:
    """The version in package.xml (``crowdnav_dsrnn.__version__`` repeats it; a test checks both agree)."""
    version = ET.parse(os.path.join(HERE, "package.xml")).getroot().findtext("version")
    if not version:
        raise RuntimeError("package.xml has no <version>")
    return version.strip()


def _tree(source_dir: str, destination: str, patterns: tuple[str, ...]) -> list[tuple[str, list[str]]]:
    """data_files entries installing ``source_dir/**/<pattern>`` under ``destination``.

    Sub-directories are kept; a missing or empty ``source_dir`` gives no entries. Paths are
    relative to this file's directory, as colcon requires.
    """
    root = Path(HERE, source_dir)
    by_directory: dict[str, list[str]] = {}
    for pattern in patterns:
        for path in root.rglob(pattern):
            if path.is_file():
                target = os.path.join(destination, path.parent.relative_to(root).as_posix())
                by_directory.setdefault(os.path.normpath(target), []).append(
                    path.relative_to(HERE).as_posix()
                )
    return [(target, sorted(files)) for target, files in sorted(by_directory.items())]


def _shebang(python: str) -> str:
    """A first line that runs ``python``, as distlib writes it for console scripts.

    The kernel limits a shebang line's length and cannot quote spaces; past that, /bin/sh
    re-executes the file with the interpreter (the line is a no-op string for Python).
    """
    if len(python) < 120 and not re.search(r"\s", python):
        return f"#!{python}\n"
    return f"#!/bin/sh\n'''exec' \"{python}\" \"$0\" \"$@\"\n' '''\n"


def _wrapper(package: str, executable: str, target: str) -> str:
    module, function = target.split(":")
    return (
        _shebang(sys.executable)
        + f'"""`ros2 run {package} {executable}`: runs {target} (written by setup.py)."""\n'
        "import sys\n\n"
        f"from {module} import {function}\n\n"
        'if __name__ == "__main__":\n'
        f"    sys.exit({function}())\n"
    )


class _InstallExecutables:
    """Mixin for install_data-like commands: also writes ``<install_dir>/lib/<pkg>/<exe>``."""

    def run(self) -> None:
        super().run()
        for package, executable, target in EXECUTABLES:
            path = Path(self.install_dir, "lib", package, executable)
            self.announce(f"writing ROS executable {path}", level=2)
            path.parent.mkdir(parents=True, exist_ok=True)
            # A symlink left by an earlier `colcon build --symlink-install` must not be written through.
            path.unlink(missing_ok=True)
            path.write_text(_wrapper(package, executable, target), encoding="utf-8")
            path.chmod(0o755)
            self.outfiles.append(str(path))


def _with_executables(command: type) -> type:
    return type(command.__name__, (_InstallExecutables, command), {})


def _editable_with_data(editable_wheel: type) -> type:
    """``editable_wheel`` that installs data_files too.

    setuptools (79 at least) asks the distribution for ``has_data()``, which does not exist, so
    ``pip install -e .`` silently skips data_files, markers and executables included.
    ``run_command`` runs a command once, so this stays right where setuptools is fixed.
    """

    class EditableWheel(editable_wheel):
        def _run_install(self, category: str) -> None:
            super()._run_install(category)
            if category == "data" and self.distribution.has_data_files():
                self.run_command("install_data")

    return EditableWheel


# Whichever install_data this setuptools provides (its module moved between versions).
cmdclass = {
    "install_data": _with_executables(Distribution().get_command_class("install_data")),
    "editable_wheel": _editable_with_data(Distribution().get_command_class("editable_wheel")),
}
try:
    # `colcon build --symlink-install` runs colcon's `symlink_data` instead of `install_data`.
    from colcon_core.distutils.commands.symlink_data import symlink_data
except ImportError:
    pass
else:
    cmdclass["symlink_data"] = _with_executables(symlink_data)


setup(
    version=_package_version(),
    python_requires=">=3.11",
    packages=find_packages(include=[pattern for name in PYTHON_PACKAGES for pattern in (name, f"{name}.*")]),
    data_files=[
        (
            "share/ament_index/resource_index/packages",
            [f"resource/{package}" for package in ROS_PACKAGES],
        ),
        ("share/crowdnav_dsrnn", ["package.xml"]),
        ("share/sim_bridge", ["resource/manifests/sim_bridge/package.xml"]),
        *_tree("config", "share/crowdnav_dsrnn/config", ("*.yaml", "*.rviz")),
        *_tree("launch", "share/crowdnav_dsrnn/launch", ("*.launch.py",)),
        *_tree("models", "share/crowdnav_dsrnn/models",
               tuple(f"{name}{suffix}" for name in INSTALLED_MODELS for suffix in (".pt", "_config.yaml"))
               + INSTALLED_FILES),
    ],
    cmdclass=cmdclass,
)
