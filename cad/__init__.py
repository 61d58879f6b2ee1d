"""cad: CAD models, surface sampling, visible-surface sampling and a simulated depth camera.

Modules: ``mesh`` (load STL/OBJ/PLY/OFF into metres, base frame), ``sampling`` (whole and
visible surface), ``camera`` (intrinsics, Kinect v2-like noise, ray-cast rendering),
``parts`` (shipped sample parts), ``scene`` (scene folders with ground truth). No dependency
on the rest of weldcorr. See docs/cad.md.
"""
