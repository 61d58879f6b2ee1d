"""weldcorr: camera-based pose correction for KUKA welding robots."""

__version__ = "0.1.0"
