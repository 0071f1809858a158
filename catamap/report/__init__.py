"""Reports: a self-contained HTML writer (:mod:`.html`), line plots drawn with
OpenCV (:mod:`.plot`), and the calibration, field-fit and lens reports built
with them."""
