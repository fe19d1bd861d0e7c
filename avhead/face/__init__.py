"""The face half of the pipeline: from Candide-3 mouth units to a rendered textured head.

In data-flow order (README, "How it works"):

- :mod:`~avhead.face.head`: textured head models (glTF/GLB, OBJ, PLY) and their parts;
- :mod:`~avhead.face.landmarks`, :mod:`~avhead.face.mouth`: where the face and lips are on a head;
- :mod:`~avhead.face.calibration`: Candide-3 placed over a head (pose, shape units), saved as JSON;
  :mod:`~avhead.face.fit_tool` (what the calibration tool edits) and
  :mod:`~avhead.face.fit_window` (its Qt window);
- :mod:`avhead.retarget` (a package of its own): Candide-3 motion mapped onto the head;
- :mod:`~avhead.face.animation`: mouth-unit tracks to per-frame head vertices;
- :mod:`~avhead.face.render`, :mod:`~avhead.face.shading`: offscreen rendering (pyrender on EGL).

Nothing here imports Qt or OpenGL at import time.
"""
