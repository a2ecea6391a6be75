"""omnisynth.loader: a rendered dataset folder as numpy arrays, for training loops and your own
calibrators (``omnisynth.load(path)``; README, "Loading a dataset").

:func:`load` reads ``dataset.json`` (the camera, the poses, the target truth) and returns a
:class:`Dataset`: ``len(ds)``, ``ds[i]``, ``ds["0003"]`` (by frame id) and ``for frame in ds``
give :class:`Frame` objects whose image and EXR layers are read only when asked. numpy only: no
Mitsuba, no ML framework. The module: :mod:`omnisynth.loader.dataset`.
"""

from __future__ import annotations

from omnisynth.loader.dataset import CAMERA_NAME, Dataset, Frame, load

__all__ = ["CAMERA_NAME", "Dataset", "Frame", "load"]
