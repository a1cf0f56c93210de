"""finger3d's interactive inspection app (viser), a thin layer over ``finger3d.reconstruct``.

Start it with ``finger3d app [--host 127.0.0.1] [--port 8080] [IMAGE]`` or from Python::

    from app import FingerApp
    srv = FingerApp(port=8080)
    print(srv.url)

Modules: ``server`` (the viser server, one client app per tab, worker pools), ``client`` (GUI
and runs of one tab), ``state`` (per-client session), ``controls`` (parameters -> config),
``scale`` (ridge period / rig / ppi), ``results`` (a run, its stages and figures),
``reference`` (the reference print and ``compare_prints``), ``panels`` / ``compare_panels`` /
``heatmap_panels`` / ``imaging`` (2D panels), ``scene`` (3D view), ``downloads``, ``samples``
(gallery), ``adapter`` (the only door into the pipeline).
"""
from .client import AppOptions
from .server import FingerApp

__all__ = ["AppOptions", "FingerApp"]
