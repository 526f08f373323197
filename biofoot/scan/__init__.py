"""Fringe projection profilometry (FPP): patterns, a virtual scanner, phase, unwrapping,
calibration and point clouds.

Conventions (one place, used by every module):

- Images are ``(rows, cols)`` arrays; a stack of captures is ``(n, rows, cols)``. Pixel
  coordinates are ``(u, v) = (col, row)`` with the centre of pixel ``(0, 0)`` at ``(0, 0)``.
- A fringe pattern with ``k`` fringes across ``w`` projector pixels along its phase axis has
  phase ``phi(x) = 2*pi*k*x/w + origin`` and is shown with shifts ``delta_n = 2*pi*n/N``:
  ``I_n = A + B*cos(phi + sign*delta_n)``. Every phase function returns ``phi - origin``, so
  phases of all frequencies are zero at projector coordinate 0 and temporal unwrapping by a
  frequency ratio is exact (a constant origin times a ratio would break it).
- Lengths in mm; cameras follow OpenCV (``x_cam = R @ X + t``, pixels from ``K``).
"""
