"""The README's standalone recipe works as written.

The commands are read from the README (the fenced block after the "standalone recipe" marker), so
the test cannot drift from what a user reads. Each ``ros2 run PKG EXE ARGS`` runs as ``ros2 run``
runs it (``<get_package_prefix(PKG)>/lib/PKG/EXE ARGS``, here the venv's editable install) from
the repository root; a probe waits for the simulator's first episode outcome. The recipe must
also set at least what the simulated graph of the launch files sets (crowdnav_dsrnn.launch_spec).
"""

from __future__ import annotations

import json
import re
import shlex
import sys
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

from std_msgs.msg import String  # noqa: E402

from crowdnav_dsrnn import launch_spec  # noqa: E402
from crowdnav_dsrnn import ros_interface as ri  # noqa: E402
from crowdnav_dsrnn.nodes import qos  # noqa: E402
from ros_helpers import Probe, spin_until  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
MARKER = "<!-- standalone recipe:"


def recipe_commands() -> list[list[str]]:
    """The ``ros2 run`` lines of the README's recipe block, split as a shell splits them."""
    text = (REPO / "README.md").read_text(encoding="utf-8")
    assert text.count(MARKER) == 1, f"the README must hold one {MARKER!r} marker"
    block = re.search(r"```bash\n(.*?)```", text[text.index(MARKER):], re.DOTALL)
    assert block is not None, "no fenced bash block after the recipe marker"
    commands = [shlex.split(line) for line in block.group(1).splitlines() if line.strip()]
    assert commands and all(c[:2] == ["ros2", "run"] for c in commands), commands
    return commands


def _ros_args(command: list[str]) -> tuple[str | None, dict[str, str], dict[str, str]]:
    """(params file, -p name:=value, -r from:=to) of a ``ros2 run`` command."""
    args = command[command.index("--ros-args") + 1:]
    params_file, parameters, remaps = None, {}, {}
    for flag, value in zip(args[::2], args[1::2]):
        name, _, setting = value.partition(":=")
        if flag == "--params-file":
            params_file = value
        elif flag == "-p":
            parameters[name] = setting
        elif flag == "-r":
            remaps[name] = setting
    return params_file, parameters, remaps


def test_recipe_sets_what_the_simulated_graph_needs():
    specs = {spec.executable: spec for spec in launch_spec.sim_graph(perception=False)}
    commands = recipe_commands()
    assert sorted(c[3] for c in commands) == sorted(specs)
    for command in commands:
        spec = specs[command[3]]
        assert command[2] == spec.package
        params_file, parameters, remaps = _ros_args(command)
        assert params_file == spec.params_file, command
        for name, value in spec.parameters:
            assert parameters.get(name) == str(value).lower(), f"{spec.name} needs -p {name}:={value}"
        assert remaps == dict(spec.remaps), command


@pytest.mark.ros
@pytest.mark.slow
def test_readme_recipe_completes_an_episode(ros, tmp_path, monkeypatch):
    import importlib.metadata
    import sysconfig

    from ament_index_python.packages import get_package_prefix

    from crowdnav_dsrnn.graph_processes import NodeProcesses

    if not list(importlib.metadata.distributions(name="crowdnav_dsrnn", path=[sysconfig.get_path("purelib")])):
        pytest.skip("crowdnav_dsrnn is not installed in this interpreter (run through `make test`)")
    make, executor = ros
    probe = Probe(make)
    outcomes = []
    probe.record(String, ri.SIM_EPISODE, qos.EPISODE_QOS, callback=lambda m: outcomes.append(json.loads(m.data)))
    monkeypatch.setenv("AMENT_PREFIX_PATH", sys.prefix)  # what `source install/setup.bash` would set
    processes = NodeProcesses(params=None, log_dir=tmp_path, env=None)
    try:
        for command in recipe_commands():
            package, executable = command[2], command[3]
            path = Path(get_package_prefix(package), "lib", package, executable)
            processes.start_command(executable, [str(path), *command[4:]], cwd=REPO)
        spin_until(executor, lambda: bool(outcomes) or processes.check_alive(), "the README recipe's first episode")
    finally:
        processes.stop()
    assert outcomes[0]["case"] == 0 and outcomes[0]["outcome"] in ("success", "collision", "timeout")
