"""egograph: a persistent 3D object map for egocentric video (EgoTrack3D with a GTSAM back end)."""

__version__ = "0.1.0"
