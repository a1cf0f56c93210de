"""``finger3d app``: serve the interactive inspection app (viser) until interrupted."""
from __future__ import annotations

import argparse
import time

HELP = "serve the interactive 3D inspection app in the browser"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("image", nargs="?", metavar="IMAGE",
                        help="photo to open first (default: the first bundled sample)")
    parser.add_argument("--host", default="127.0.0.1",
                        help="address to bind (default 127.0.0.1; 0.0.0.0 serves the network)")
    parser.add_argument("--port", type=int, default=8080,
                        help="port (default 8080; the next free one is used if it is busy)")
    parser.add_argument("--max-upload-mb", type=float, default=20.0,
                        help="largest accepted upload in MB (default 20)")
    parser.add_argument("--workers", type=int, default=4,
                        help="worker threads running reconstructions for all tabs (default 4)")
    scale = parser.add_mutually_exclusive_group()
    scale.add_argument("--ppi", type=float, default=None, metavar="N",
                       help="the first photo's ppi on the finger (the app's scale control starts "
                            "on it; default: the ridge-period rule, or the ds1 rig for ds1 samples)")
    scale.add_argument("--rig", default=None, metavar="NAME",
                       help="start the scale control on this rig (ds1)")
    parser.add_argument("--view", default=None, metavar="NAME",
                        help="the rig's view of the first photo (default: read from its file name)")


def scale_from_args(args: argparse.Namespace, initial=None):
    """The :class:`app.scale.ScaleChoice` of ``--ppi`` / ``--rig`` / ``--view`` (None: neither)."""
    from finger3d.errors import ConfigError

    from app.scale import ScaleChoice, rig

    if args.ppi is not None:
        if not 25.0 <= args.ppi <= 20000.0:
            raise ConfigError(f"--ppi must be between 25 and 20000, got {args.ppi:g}")
        return ScaleChoice("ppi", ppi=float(args.ppi))
    if args.rig is None:
        if args.view is not None:
            raise ConfigError("--view needs --rig (e.g. --rig ds1 --view front)")
        return None
    if args.rig != "ds1":
        raise ConfigError(f"the app's scale control offers the ds1 rig, not {args.rig!r}")
    view = rig(args.rig).view(args.view, filename=None if initial is None else initial.image)
    return ScaleChoice("rig", args.rig, view.name)


def run(args: argparse.Namespace) -> int:
    from finger3d.io import read_image

    from app import AppOptions, FingerApp
    from app.samples import sample_for_path

    initial = None
    if args.image:
        read_image(args.image)  # fail now, with the CLI's error message, if it is not an image
        initial = sample_for_path(args.image)
    options = AppOptions(max_upload_bytes=int(args.max_upload_mb * 2**20),
                         scale=scale_from_args(args, initial))
    srv = FingerApp(args.host, args.port, initial=initial, options=options, workers=args.workers)
    print(f"finger3d app: serving {srv.url}  (Ctrl+C to stop)", flush=True)
    try:
        while True:
            time.sleep(3600)
    finally:
        srv.stop()
