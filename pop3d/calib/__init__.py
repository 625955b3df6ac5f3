"""Calibration, synchronisation and mo-cap import.

Modules
-------
charuco     ChArUco board detection and intrinsics
extrinsics  camera pose from clicked mo-cap markers or a 2D-3D CSV (PnP + RANSAC), refinement
ledsync     LED flash detection in video and mo-cap, train matching, offset + drift, SyncArray
synccheck   non-periodic sync check: project mo-cap markers into the video, best lag
vicon       Vicon Nexus CSV reader (``read_vicon_csv``)
c3d         C3D reader (``read_c3d``, ezc3d)
importers   ``read_mocap``: Vicon CSV, C3D or Raw3DTrackingData.csv by content
assign      marker-to-bird/body assignment, marker templates from a calm stretch
swaps       label-swap detection and repair
formats     calibration importers/exporters (Anipose TOML, OpenCV YAML/XML, Label3D/DANNCE .mat, pickles)
plots       PNG plots (matplotlib, Agg)

Submodules are imported on use; ``import pop3d.calib`` loads nothing heavy.
"""
