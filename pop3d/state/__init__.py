"""GUI-free application state: the one current frame (Playhead), the undo History
and the Session that ties a sequence to its workspace results. psygnal signals,
no Qt: the app's widgets draw this state and turn gestures into commands."""
