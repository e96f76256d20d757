"""The Foxglove layout, sized to a team: one series per robot in each plot.

The shipped file (``recording/layouts/formations-layout.json``) is the layout for
``DEFAULT_ROBOTS`` robots; ``layout(robots)`` gives the same panels with one
series per robot, coloured as the robot's body in the 3D panel.
"""

from __future__ import annotations

import copy
import importlib.resources
import json
import re
from pathlib import Path
from typing import Any

from recording.scene import PALETTE

LAYOUT = Path(str(importlib.resources.files("recording") / "layouts" / "formations-layout.json"))
DEFAULT_ROBOTS = 4
MAX_ROBOTS = 1024
_ROBOT_ZERO = re.compile(r"(\{id==)0(\})|(/robot/)0(/)")


def robot_hex(robot: int) -> str:
    """The robot's colour (recording.scene.PALETTE) as #rrggbb."""
    r, g, b = PALETTE[robot % len(PALETTE)]
    return "#" + "".join(f"{round(c * 255):02x}" for c in (r, g, b))


def _for_robot(series: dict[str, Any], robot: int) -> dict[str, Any]:
    one = dict(series)
    one["value"] = _ROBOT_ZERO.sub(lambda m: f"{m[1] or m[3]}{robot}{m[2] or m[4]}", series["value"])
    one["label"] = f"robot {robot}"
    one["color"] = robot_hex(robot)
    return one


def layout(robots: int = DEFAULT_ROBOTS) -> dict[str, Any]:
    """The shipped layout with each plot's series for robots 0 .. robots-1."""
    if not 1 <= robots <= MAX_ROBOTS:
        raise ValueError(f"robots must be 1..{MAX_ROBOTS}, got {robots}")
    shipped: dict[str, Any] = json.loads(LAYOUT.read_text())
    sized = copy.deepcopy(shipped)
    for key, panel in sized["configById"].items():
        if key.startswith("Plot!"):
            first = panel["paths"][0]
            panel["paths"] = [_for_robot(first, robot) for robot in range(robots)]
    return sized


def layout_text(robots: int = DEFAULT_ROBOTS) -> str:
    """``layout(robots)`` as the shipped file is written: indented JSON with a final newline."""
    return json.dumps(layout(robots), indent=2, ensure_ascii=False) + "\n"
