"""The ``app`` command: the interactive calibration tool in the browser."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from catamap.app.server import App, address, make_server
from catamap.commands.errors import CommandError
from catamap.model import calibration as calib_mod
from catamap.util.fileio import read_image
from catamap.util.options import option


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("app", help="interactive calibration tool in the browser (local web server)",
                       description="Start the interactive calibration tool: a local web server; open the "
                                   "address it prints in a browser.")
    p.add_argument("--calib", help="calibration file to start from (default: the built-in reference robot)")
    p.add_argument("--image", help="camera image to start with (default: a rendered image of the reference robot)")
    p.add_argument("--port", type=option("--port"), default=8765,
                   help="TCP port (default 8765; 0 picks a free one)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to bind (default 127.0.0.1: this computer only; 0.0.0.0 opens it to the network)")
    p.add_argument("--workdir", default=".",
                   help="working folder: the only folder whose files are served, opened and saved (default: .)")
    p.set_defaults(func=cmd_app)


def cmd_app(args) -> int:
    if not 0 <= args.port <= 65535:
        raise CommandError(f"--port: expected 0..65535, got {args.port}")
    calib = calib_mod.load_or_reference(args.calib)
    image = None
    name = "image"
    if args.image:
        image = read_image(args.image)
        name = Path(args.image).name
    app = App(calib, image, name, workdir=args.workdir)
    try:
        server = make_server(app, args.host, args.port)
    except OSError as exc:
        raise CommandError(f"cannot listen on {args.host}:{args.port} ({exc.strerror}); try --port 0") from None
    print(f"catamap app: open {address(server)} in a browser (working folder {app.workdir}; Ctrl-C stops)",
          flush=True)
    if args.host not in ("127.0.0.1", "localhost", "::1"):
        print(f"catamap app: warning: bound to {args.host}: anyone on the network can use the tool",
              file=sys.stderr, flush=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.server_close()
    return 0
