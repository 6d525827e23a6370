"""The robotics field's file formats: a run as an MCAP file of Foxglove messages, or as a
ROS 2 bag of standard ROS messages (docs/formats.md lists every topic).

* :mod:`.record`: :class:`RunData` (a run as an exporter sees it), topic names, the JSON
  messages and their schemas; numpy only;
* :mod:`.mcap_file`: :func:`write_mcap`, with the Foxglove SDK (``foxglove-sdk``);
* :mod:`.scene`: the 3D scene (bodies, links, arena, trails) as Foxglove ``SceneUpdate``;
* :mod:`.rosbag`: :func:`write_rosbag2`, with ``rosbags``;
* :mod:`.stream`: a run played live to Foxglove over the SDK's WebSocket server.

This is the only package that imports ``foxglove``, ``mcap`` and ``rosbags`` (the
``formats`` extra), each on use: :func:`write_mcap` and :func:`write_rosbag2` say in one
line which extra to install when a library is missing. It sits at L4 beside ``metrics``: a
pure consumer of the :class:`~formtrack.Trajectory` record, so workflows (export, run), the
runtime and the console can all write or stream a run without reaching up a layer.
"""

from __future__ import annotations

import importlib
from pathlib import Path

from formtrack.errors import FormtrackError
from formtrack.formats.record import RunData

__all__ = ["FORMATS", "RunData", "require", "write_mcap", "write_rosbag2"]

#: ``--to`` names.
FORMATS = ("mcap", "rosbag2")

_INSTALL = "pip install 'formtrack[formats]'"


def require(module: str, what: str) -> None:
    """Import ``module`` or raise one line naming the extra that brings it."""
    try:
        importlib.import_module(module)
    except ImportError:
        raise FormtrackError(f"{what} needs the {module} package: {_INSTALL}") from None


def write_mcap(run: RunData, path: Path) -> None:
    """Write ``run`` to the MCAP file ``path`` (see :mod:`formtrack.formats.mcap_file`)."""
    require("foxglove", "MCAP export")
    from formtrack.formats.mcap_file import write_mcap as write

    write(run, path)


def write_rosbag2(run: RunData, path: Path, storage: str = "mcap") -> None:
    """Write ``run`` as a ROS 2 bag folder ``path`` (see :mod:`formtrack.formats.rosbag`)."""
    require("rosbags", "ROS 2 bag export")
    from formtrack.formats.rosbag import write_rosbag2 as write

    write(run, path, storage)
