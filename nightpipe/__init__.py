"""nightpipe: physically based night-vision grading (Jensen et al. 2001, §3).

The grade is a node graph of pure stages on XYZV arrays (absolute units: Y in cd/m², V in scotopic
cd/m²). See :mod:`nightpipe.stages`, :mod:`nightpipe.graph` and :mod:`nightpipe.io`.
"""

__version__ = "0.1.0"
