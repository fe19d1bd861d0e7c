"""The joint audio-visual HMM (AV-HMM): parameters, emissions, forward-backward, Baum-Welch.

- :class:`AVHMM` — the estimator (hmmlearn / scikit-learn shaped);
- :class:`HMMParams` — its parameters as a frozen dataclass with versioned save/load;
- :mod:`~avhead.hmm.emissions` — Gaussian log-likelihoods of all components via one GEMM;
- :mod:`~avhead.hmm.forward_backward` — compiled forward-backward and Viterbi;
- :mod:`~avhead.hmm.baum_welch`, :mod:`~avhead.hmm.init`, :mod:`~avhead.hmm.monitor`.
"""

from avhead.hmm.estimator import AVHMM
from avhead.hmm.monitor import ConvergenceMonitor
from avhead.hmm.params import HMMParams

__all__ = ["AVHMM", "HMMParams", "ConvergenceMonitor"]
