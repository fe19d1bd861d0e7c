"""Isolated-token recognisers of the model observer: per-label HMMs and a template classifier.

Both map one token (a sequence of feature frames) to a score per response label that acts as a
log-likelihood ``log p(O | w)`` (up to a constant shared by the labels), so that two streams can
be fused by the multi-stream rule ``λ log p(O_A | w) + (1 − λ) log p(O_V | w)``.

- :class:`LabelHMMs`: one left-to-right HMM per label (``avhead.hmm.AVHMM``, the project's own
  Baum-Welch estimator, diagonal Gaussians), scored by the forward algorithm; the classical
  isolated-word recogniser.
- :class:`TemplateLDA`: each token resampled to a fixed number of frames, flattened, classified
  by linear discriminant analysis with a shrunk shared covariance (scikit-learn); its
  class-conditional Gaussian log-densities are the scores. Better when tokens are few and short.

:func:`cross_validate` gives held-out scores by stratified folds over tokens, used both to choose
between the two (by cross-validated accuracy) and to choose the fusion weights.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from analysis.errors import AnalysisError

__all__ = [
    "LabelHMMs",
    "TemplateLDA",
    "RECOGNISERS",
    "make_recogniser",
    "with_deltas",
    "cross_validate",
    "stratified_folds",
]


def with_deltas(x: np.ndarray) -> np.ndarray:
    """Features and their first differences (central, edges repeated): shape (T, 2 D).

    Parameters
    ----------
    x : ndarray
        Features, shape (T, D).

    Returns
    -------
    ndarray
        Shape (T, 2 D).
    """
    x = np.asarray(x, dtype=np.float64)
    if x.shape[0] < 2:
        return np.concatenate([x, np.zeros_like(x)], axis=1)
    padded = np.concatenate([x[:1], x, x[-1:]])
    return np.concatenate([x, 0.5 * (padded[2:] - padded[:-2])], axis=1)


def _check(tokens: Sequence[np.ndarray], labels: Sequence[str]) -> None:
    if len(tokens) != len(labels) or not tokens:
        raise AnalysisError(
            f"expected one label per token and at least one token, got {len(tokens)} tokens "
            f"and {len(labels)} labels"
        )


class LabelHMMs:
    """One left-to-right diagonal-Gaussian HMM per label (see the module docstring).

    Parameters
    ----------
    n_states : int, optional
        States per label (default 3).
    covariance_floor : float, optional
        Variance floor relative to the data variance.
    n_iter : int, optional
        EM iterations.
    """

    name = "hmm"

    def __init__(self, *, n_states: int = 3, covariance_floor: float = 0.05, n_iter: int = 20):
        self.n_states = n_states
        self.covariance_floor = covariance_floor
        self.n_iter = n_iter

    def fit(self, tokens: Sequence[np.ndarray], labels: Sequence[str]) -> LabelHMMs:
        from avhead.hmm import AVHMM

        _check(tokens, labels)
        self.labels_ = tuple(sorted(set(labels)))
        self.models_ = {}
        for label in self.labels_:
            seqs = [t for t, lab in zip(tokens, labels, strict=True) if lab == label]
            n = max(1, min(self.n_states, min(s.shape[0] for s in seqs)))
            model = AVHMM(
                n,
                1,
                "diag",
                n_iter=self.n_iter,
                covariance_floor=self.covariance_floor,
                transition_floor=0.0,
                params="tmcw",
                init_params="mcw",
                random_state=0,
            )
            model.startprob_ = np.eye(n)[0]
            trans = np.zeros((n, n))
            for i in range(n):
                trans[i, i] = 0.5 if i < n - 1 else 1.0
                if i < n - 1:
                    trans[i, i + 1] = 0.5
            model.transmat_ = trans
            model.fit(np.concatenate(seqs), [s.shape[0] for s in seqs])
            self.models_[label] = model
        return self

    def score(self, tokens: Sequence[np.ndarray]) -> np.ndarray:
        """log p(O | w), shape (n_tokens, n_labels) in :attr:`labels_` order."""
        from avhead.hmm.baum_welch import score_sequences
        from avhead.hmm.emissions import Frame

        if not hasattr(self, "models_"):
            raise AnalysisError("this recogniser is not fitted yet: call fit() first")
        X = np.concatenate(tokens)
        lengths = np.array([t.shape[0] for t in tokens], dtype=np.int64)
        out = np.empty((len(tokens), len(self.labels_)))
        for j, label in enumerate(self.labels_):
            params = self.models_[label].params_
            frame = Frame.of_params(params)
            work = params.affine(frame.shift, frame.scale)
            per_seq = score_sequences(work, frame.apply(X), lengths)
            out[:, j] = per_seq + lengths * frame.log_jacobian()
        # a token shorter than a label's left-to-right chain cannot reach its last state
        return np.where(np.isfinite(out), out, -1e300)


class TemplateLDA:
    """Fixed-length templates classified by shrinkage LDA (see the module docstring).

    Parameters
    ----------
    n_points : int, optional
        Resampled points per token (default 8).
    """

    name = "lda"

    def __init__(self, *, n_points: int = 8):
        self.n_points = n_points

    def _vectors(self, tokens: Sequence[np.ndarray]) -> np.ndarray:
        rows = []
        for t in tokens:
            t = np.asarray(t, dtype=np.float64)
            src = np.linspace(0.0, 1.0, t.shape[0]) if t.shape[0] > 1 else np.zeros(1)
            dst = np.linspace(0.0, 1.0, self.n_points)
            cols = [
                np.interp(dst, src, t[:, d]) if t.shape[0] > 1 else np.repeat(t[0, d], dst.size)
                for d in range(t.shape[1])
            ]
            rows.append(np.concatenate(cols))
        return np.asarray(rows)

    def fit(self, tokens: Sequence[np.ndarray], labels: Sequence[str]) -> TemplateLDA:
        from sklearn.discriminant_analysis import LinearDiscriminantAnalysis

        _check(tokens, labels)
        self.labels_ = tuple(sorted(set(labels)))
        X = self._vectors(tokens)
        self.lda_ = LinearDiscriminantAnalysis(solver="lsqr", shrinkage="auto", priors=None)
        self.lda_.fit(X, np.asarray(labels))
        return self

    def score(self, tokens: Sequence[np.ndarray]) -> np.ndarray:
        if not hasattr(self, "lda_"):
            raise AnalysisError("this recogniser is not fitted yet: call fit() first")
        # decision_function = class log-density + log prior + const; remove the prior
        scores = self.lda_.decision_function(self._vectors(tokens))
        scores = scores - np.log(self.lda_.priors_)[None, :]
        order = [list(self.lda_.classes_).index(lab) for lab in self.labels_]
        return scores[:, order]


RECOGNISERS = {"hmm": LabelHMMs, "lda": TemplateLDA}


def make_recogniser(name: str, **kwargs):
    """A recogniser by name (``hmm`` or ``lda``).

    Parameters
    ----------
    name : str
        The name.
    **kwargs
        Its hyper-parameters.

    Returns
    -------
    LabelHMMs or TemplateLDA
        Unfitted.
    """
    try:
        return RECOGNISERS[name](**kwargs)
    except KeyError:
        raise AnalysisError(
            f"unknown recogniser {name!r}; expected one of {', '.join(RECOGNISERS)}"
        ) from None


def stratified_folds(labels: Sequence[str], *, n_folds: int, seed: int = 0) -> np.ndarray:
    """Fold index per token: each label's tokens dealt round-robin over the folds (seeded).

    Parameters
    ----------
    labels : sequence of str
        Label per token.
    n_folds : int
        Number of folds.
    seed : int, optional
        Seed.

    Returns
    -------
    ndarray
        Fold index per token.
    """
    labels = np.asarray(labels)
    rng = np.random.default_rng(seed)
    fold = np.empty(labels.size, dtype=int)
    for label in sorted(set(labels.tolist())):
        idx = np.flatnonzero(labels == label)
        rng.shuffle(idx)
        fold[idx] = (np.arange(idx.size) + rng.integers(n_folds)) % n_folds
    return fold


def cross_validate(
    make, tokens: Sequence[np.ndarray], labels: Sequence[str], folds: np.ndarray
) -> tuple[np.ndarray, tuple[str, ...]]:
    """Held-out scores of every token (trained on the other folds): (n_tokens, n_labels).

    Parameters
    ----------
    make : callable
        Makes an unfitted recogniser.
    tokens : sequence of ndarray
        The tokens.
    labels : sequence of str
        Their labels.
    folds : ndarray
        Fold per token.

    Returns
    -------
    tuple
        (scores (n_tokens, n_labels), label names).
    """
    labels = list(labels)
    names = tuple(sorted(set(labels)))
    out = np.full((len(tokens), len(names)), np.nan)
    for f in np.unique(folds):
        train = np.flatnonzero(folds != f)
        test = np.flatnonzero(folds == f)
        rec = make().fit([tokens[i] for i in train], [labels[i] for i in train])
        cols = [names.index(lab) for lab in rec.labels_]
        scores = np.full((test.size, len(names)), -1e300)
        scores[:, cols] = rec.score([tokens[i] for i in test])
        out[test] = scores
    return out, names
