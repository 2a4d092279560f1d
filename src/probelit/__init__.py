"""probelit: virtual objects in camera video, lit by the real room through a mirror-ball probe.

Pipeline by stage, data flowing one way::

    io -> tracking -> probe -> lighting -> render -> composite -> apps

Conventions (frames, units, formats) are those of CONVENTIONS.md and live once, in
:mod:`probelit.core`.
"""

__version__ = "0.1.0"
