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


def run(args: argparse.Namespace) -> int:
    from finger3d.io import read_image

    from app import AppOptions, FingerApp
    from app.samples import sample_for_path

    initial = None
    if args.image:
        read_image(args.image)  # fail now, with the CLI's error message, if it is not an image
        initial = sample_for_path(args.image)
    options = AppOptions(max_upload_bytes=int(args.max_upload_mb * 2**20))
    srv = FingerApp(args.host, args.port, initial=initial, options=options, workers=args.workers)
    print(f"finger3d app: serving {srv.url}  (Ctrl+C to stop)", flush=True)
    try:
        while True:
            time.sleep(3600)
    finally:
        srv.stop()
