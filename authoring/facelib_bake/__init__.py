"""facelib-bake: the authoring half of FaceLib (docs/DESIGN.md §3)."""
__version__ = "0.1.0"
