"""avhead: speech-driven animation of generic 3D head models (Terissi et al., ICME 2011).

The synthesis pipeline lives here (features, Candide-3, tracking, AV-HMM, inversion,
retargeting, rendering, video I/O). Heavy optional parts (Qt, the renderer) are imported lazily
by the functions that need them, so ``import avhead`` stays fast and headless.
"""

from avhead.errors import AvheadError

__version__ = "0.1.0"

__all__ = ["AvheadError", "__version__"]
