"""The 3D-POP annotation pipeline, headless: poses, annotations, triangulation, templates, propagation.

Modules (see docs/pipeline.md): :mod:`.kabsch`, :mod:`.poses`, :mod:`.annotations`,
:mod:`.triangulate`, :mod:`.template`, :mod:`.propagate`, :mod:`.outputs`,
:mod:`.simulate`, :mod:`.validate`, and :mod:`.steps` (the steps on a sequence
folder, as run by ``pop3d run``). Nothing is imported here, so importing one
module stays cheap.
"""
