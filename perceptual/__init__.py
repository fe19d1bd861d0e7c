"""perceptual: protocols, noise, stimulus sets, trial lists, the response store and the Qt GUI.

It may import :mod:`avhead`, never :mod:`analysis`: the GUI stores responses and analysis reads
the store.
"""
