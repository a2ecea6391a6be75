"""A dataset as a static web page (``omnisynth view DATASET --out SITE``): the frames with
their truth corners, the EXR's geometry layers as colour maps, the camera centres from above,
and, given a validate report, each calibration's reprojected corners.

``site`` writes the folder (staged, renamed into place); ``layers`` makes the colour maps,
``trajectory`` the SVG views of the camera centres, ``report`` reads a validate report folder.
The page (``page.html``, ``viewer.js``, ``viewer.css``) uses no library and fetches nothing,
so it opens from file:// in a browser with no network.
"""
