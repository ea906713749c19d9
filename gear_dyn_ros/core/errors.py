"""
Exception types, one per failure kind, under one base.

Every failure the product reports to a user is a :class:`GearDynError`; the CLI prints its
message in one line and exits with status 2, the node rejects the input and reports it.

- :class:`ConfigError`: a configuration value, file, option or parameter that cannot be used;
  the message names the key, the value and what is allowed.
- :class:`BagError`: a bag that cannot be read, written or repaired.
- :class:`IntegrationError`: the integrator cannot go on (a work cap exceeded, a state that
  left the finite range).
- :class:`OutputError`: an output file that could not be written (``filename``,
  ``strerror``, and ``note``: what was kept).
"""


class GearDynError(Exception):
    """Base of every failure gear_dyn_ros reports; the message says why."""


class ConfigError(GearDynError, ValueError):
    """A configuration value or file that cannot be used; the message says why."""


class BagError(GearDynError):
    """A bag that cannot be read, written or repaired; the message says why."""


class IntegrationError(GearDynError, RuntimeError):
    """The integration cannot go on (an exceeded cap, a non-finite state); says why."""


class OutputError(GearDynError, OSError):
    """
    An output file could not be written.

    ``filename`` is the file, ``strerror`` the OS error, ``note`` what was kept.
    """

    def __init__(self, code, strerror, filename, note=''):
        OSError.__init__(self, code, strerror, str(filename))
        self.note = note

    def __str__(self):
        note = f'; {self.note}' if self.note else ''
        return f'{self.filename}: cannot write ({self.strerror}){note}'
