"""Sub-commands of the ``avhead`` command that belong to :mod:`analysis`."""
