"""Calibration and synchronisation (mo-cap import is in :mod:`pop3d.mocap`).

Modules
-------
charuco     ChArUco board detection and intrinsics
extrinsics  camera pose from clicked mo-cap markers or a 2D-3D CSV (PnP + RANSAC), refinement
ledsync     LED flash detection in video and mo-cap, train matching, offset + drift, SyncArray
ledfind     the LED found in the image (``--led-box auto``), or the signals of a drawn box
flashedges  switch-on/off edges of each flash, timed from partly lit frames
syncfit     the video -> mo-cap line through every edge's window, drift claimed only when bounded
synccheck   non-periodic sync check: project mo-cap markers into the video, best lag
formats     calibration importers/exporters (Anipose TOML, OpenCV YAML/XML, Label3D/DANNCE .mat, pickles)
plots       PNG plots (matplotlib, Agg)

Submodules are imported on use; ``import pop3d.calib`` loads nothing heavy.
"""
