"""Export of dataset subsets for training: COCO, DeepLabCut, YOLO, 3D-POP layout, N6000, 3D.

See docs/export.md. The pieces: :mod:`.source` (what is read), :mod:`.select`
(selection rules, sampling, splits, leakage), :mod:`.boxes`, :mod:`.images`
(frame-exact, resumable image extraction), one module per format, and
:mod:`.manifest`.
"""
