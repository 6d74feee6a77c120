"""Synthetic egocentric scenes with full ground truth (``egograph synth``).

``generate(preset, seed, out)`` writes a sequence folder (see
``docs/synthetic.md``): indoor rooms with furniture and small objects, a head
camera that walks, looks down at surfaces and turns fast, and a hand that
picks objects up, carries them and puts them down elsewhere.
"""

from egograph.synth.generate import SynthInfo, build, generate, make_intrinsics
from egograph.synth.presets import PRESETS, SynthOptions, resolve_options

__all__ = ["generate", "build", "make_intrinsics", "SynthInfo", "SynthOptions", "PRESETS", "resolve_options"]
