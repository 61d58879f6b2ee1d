"""weldcorr's configuration: one pydantic tree, one place for defaults.

- ``weldcorr.config.pipeline``: frames, filters, registration reference, gates (the pose core).
- ``weldcorr.config.cell``: a cell (camera source, calibration, parts, controller, API, storage).
"""
