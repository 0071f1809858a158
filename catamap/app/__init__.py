"""catamap's interactive calibration tool: a local web application.

``catamap app`` starts :mod:`catamap.app.server` (standard library HTTP
server) on 127.0.0.1 and serves one page (``static/``: plain HTML, CSS and
JavaScript, no build step, nothing from the network).  The page shows the
camera image with switchable overlays and the bird's-eye view, a slider per
calibration parameter (:mod:`catamap.app.params`), a readout of the ground
position under the pointer, and buttons for the automatic mode, the field
fit, undo/redo, opening and saving calibrations and exporting the map.
Computations are in :mod:`catamap.app.engine`; every ground position comes
from :mod:`catamap.trace`.
"""
