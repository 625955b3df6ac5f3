"""pop3d-app: the PySide6 desktop app over the GUI-free :mod:`pop3d` backend.

One widget class per module (``video_view.py`` -> ``VideoView``). Widgets read
state from a :class:`pop3d.state.session.Session` and write the current frame
only through its :class:`~pop3d.state.playhead.Playhead`.
"""
