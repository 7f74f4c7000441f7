"""``mdcad run``: the tracking daemon (cameras -> poses over UDP/JSON, protocol v1).

Without ``--config`` (and with no cameras configured) it runs on the built-in simulated rig and
serves on 127.0.0.1, port 7110. SIGTERM stops it within 2 s, SIGHUP reloads the config.
"""

from __future__ import annotations

import logging
import os
import sys

from mdcad.server.protocol import DEFAULT_PORT

__all__ = ["add_arguments", "run"]


def add_arguments(parser) -> None:
    parser.add_argument("--config", metavar="FILE", help="YAML config (default: built-in, simulated rig)")
    parser.add_argument("--host", help="address to bind (overrides server.host; default 127.0.0.1)")
    from mdcad.commands.args import port

    parser.add_argument(
        "--port",
        type=port(allow_zero=True),
        help=f"UDP port (overrides server.port; default {DEFAULT_PORT}; 0: any free one)",
    )
    parser.add_argument("--http", metavar="HOST:PORT",
                        help="serve the live view there (overrides view.http; docs/viewer.md)")  # fmt: skip
    parser.add_argument("--vmc", metavar="HOST:PORT",
                        help="also send VMC protocol (OSC) bundles there "
                             "(overrides vmc; docs/clients.md)")  # fmt: skip


def run(args) -> int:
    from mdcad.config import load_config
    from mdcad.server.daemon import Daemon

    cfg = load_config(args.config)
    if not getattr(args, "verbose", 0) and not getattr(args, "quiet", False):
        logging.getLogger("mdcad").setLevel(cfg.logging.level.upper())
    from mdcad.server.priority import apply_nice

    apply_nice(cfg.pipeline.nice)  # before any thread or camera process: they inherit it
    vmc = None
    if getattr(args, "vmc", None):
        from mdcad.server.vmc import parse_destination

        try:
            vmc = parse_destination(args.vmc)
        except ValueError as exc:
            print(f"mdcad run: --vmc: {exc}", file=sys.stderr)
            return 2
    daemon = Daemon(cfg, host=args.host, port=args.port, http=args.http, vmc=vmc)
    daemon.on_view = lambda url: print(f"mdcad run: live view on {url}", file=sys.stderr, flush=True)
    code = daemon.run()
    from mdcad.distributed.remote import zenoh_was_used

    if daemon.stuck or zenoh_was_used():
        # A thread stuck in native code (a driver, a kernel): do not wait for it at interpreter exit.
        # Zenoh's runtime threads may still release Python objects after the session closed, which
        # during finalization aborts the process: everything is stopped and flushed, exit here.
        logging.shutdown()
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code
