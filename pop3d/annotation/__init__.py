"""Annotation-time code, GUI-free: the user's clicks and what helps while clicking.

Modules
-------
store    the click store (``AnnotationStore``: per frame, bird, keypoint and camera; its CSV)
live     triangulation of one frame's clicks while annotating (``live_triangulation``)
suggest  frames worth annotating (``suggest_frames``: pose diversity, spread over the recording)

Review-time code (verdicts, fixes, the edit journal) is in :mod:`pop3d.review`.
"""
