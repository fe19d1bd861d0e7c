"""The model observer: recognises each stimulus from its noisy sound and the mouth it shows.

It is an instrument for regression checks, protocol pilots and comparisons of heads and
models, not a model of human listeners (see docs/observer.md).
"""
