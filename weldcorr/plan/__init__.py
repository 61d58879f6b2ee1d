"""``weldcorr plan``: predict, before a camera is mounted, how well it will hold a part.

- ``inputs``: the part, the camera's noise (a preset's or a measured one), the mounting, the
  fixture's range and the gate limits, as checked frozen objects, and their loaders;
- ``information``: the information the camera's pixels carry about the part's pose (the model
  the pipeline's uncertainty follows, with the noise's correlation counted);
- ``prediction``: per pose drawn over the range, the predicted 1-sigma and whether the gates
  will accept it; the share accepted; the weakest direction;
- ``sweep``: the same over a grid of mountings, best first;
- ``picture``: where on the part the information comes from, and the sweep's map;
- ``output``: the report's lines and JSON.
"""
