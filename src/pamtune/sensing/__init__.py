"""Sensing: sensor models, the camera joint-angle tracker and the angle stream.

Sub-packages and modules are imported on demand (``pamtune.sensing.vision`` pulls in OpenCV),
so importing :mod:`pamtune.sensing` itself stays cheap.

- :mod:`pamtune.sensing.stream` -- UDP angle stream (sender/receiver) for the bench server.
- :mod:`pamtune.sensing.vision` -- coloured-target / ArUco tracker (thesis section 5.3.2).
"""
from __future__ import annotations
