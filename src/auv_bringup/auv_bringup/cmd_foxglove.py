"""``auv foxglove [--port 8765] [--topics ...] [--expose [ADDRESS]] [--use-sim-time]``.

Serves the live graph's topics to the Foxglove app (:mod:`auv_bringup.tools.foxglove_bridge`);
``auv launch --foxglove`` starts it beside the graph; ``--write-layout`` writes the layout
(:mod:`auv_bringup.tools.foxglove_layout`). How to open both, live and on a bag:
docs/foxglove.md.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from auv_bringup.tools.foxglove_bridge import serve
from auv_bringup.tools.foxglove_layout import layout_json, settings_from_config
from auv_bringup.tools.rosutil import full_name, run_stoppable
from auv_ros.paths import default_config_dir

HELP = "serve the graph's topics to Foxglove over its WebSocket protocol (foxglove-sdk)"
LOOPBACK = "127.0.0.1"
"""Default bind address: only this machine can connect."""
EXPOSE_DEFAULT = "0.0.0.0"
"""Bind address of ``--expose`` without an address: every interface."""
DEFAULT_PORT = 8765
"""Foxglove's usual WebSocket port."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--port",
        type=int,
        default=DEFAULT_PORT,
        help="TCP port of the WebSocket server (default: %(default)s; 0: any free port)",
    )
    parser.add_argument(
        "--topics",
        nargs="+",
        metavar="TOPIC",
        help="serve only these topics (default: every topic with a publisher)",
    )
    parser.add_argument(
        "--expose",
        nargs="?",
        const=EXPOSE_DEFAULT,
        default=None,
        metavar="ADDRESS",
        help=f"bind ADDRESS (without one: {EXPOSE_DEFAULT}, every interface) "
        f"instead of {LOOPBACK}; whoever reaches it sees the graph",
    )
    parser.add_argument(
        "--use-sim-time",
        action="store_true",
        help="log time and server time from /clock (auv launch --sim-time)",
    )
    parser.add_argument(
        "--include-hidden-topics",
        action="store_true",
        help="also serve hidden topics (a name part starting with '_')",
    )
    parser.add_argument(
        "--polling-interval",
        type=float,
        default=0.5,
        help="seconds between topic discovery scans (default: %(default)s)",
    )
    parser.add_argument(
        "--write-layout",
        metavar="FILE",
        help="write the Foxglove layout of the configuration (plane limit, depth "
        "offset) to FILE and exit",
    )
    parser.add_argument(
        "--config-dir",
        help="with --write-layout: the directory of vehicle.yaml and depth_autopilot.yaml",
    )


def bind_address(expose: str | None) -> str:
    """The address the server binds: :data:`LOOPBACK` unless ``--expose [ADDRESS]``."""
    return LOOPBACK if expose is None else expose


def check_arguments(args: argparse.Namespace) -> None:
    """ValueError naming the option of a port outside 0-65535 or a polling interval ≤ 0."""
    if not 0 <= args.port <= 65535:
        raise ValueError(f"--port: {args.port} is not a TCP port (0-65535)")
    if not args.polling_interval > 0:
        raise ValueError(f"--polling-interval: must be > 0 s, got {args.polling_interval}")


def write_layout(out: Path, config_dir: str | None) -> int:
    """Write the layout of ``config_dir`` (default: the installed config) to ``out``."""
    settings = settings_from_config(Path(config_dir) if config_dir else default_config_dir())
    out.write_text(layout_json(settings))
    print(
        f"wrote {out} (plane limit {settings.plane_limit:g} rad, "
        f"depth offset {settings.depth_offset:g} m)"
    )
    return 0


def run(args: argparse.Namespace) -> int:
    """Serve until SIGINT / SIGTERM (exit 0); exit 1 if the server cannot start (port taken)."""
    check_arguments(args)
    if args.write_layout:
        return write_layout(Path(args.write_layout), args.config_dir)
    host = bind_address(args.expose)
    if host != LOOPBACK:
        print(
            f"[WARN] auv foxglove: binding {host}: every machine that reaches it sees the "
            f"graph's topics",
            flush=True,
        )
    topics = None if args.topics is None else [full_name(t) for t in args.topics]
    return run_stoppable(
        lambda a: serve(
            host=host,
            port=a.port,
            topics=topics,
            use_sim_time=a.use_sim_time,
            include_hidden=a.include_hidden_topics,
            polling_interval=a.polling_interval,
        ),
        args,
    )
