"""The toolkit's own exception types.

Every check of user input in :mod:`fourier_sac` raises a :class:`ValidationError` (a
``ValueError``) or a :class:`ValidationTypeError` (also a ``TypeError``), whose message
names the argument, the rule and the offending value. The command line reports exactly
these (and file-system errors) as one line; any other exception is a bug and keeps its
traceback.

Examples
--------
>>> import fourier_sac as fs
>>> try:
...     fs.FourierBasis(16, cutoff=5, max_frequency=2)
... except fs.ValidationError as exc:
...     print(type(exc).__name__, isinstance(exc, ValueError))
ValidationError True
"""

from __future__ import annotations

import numpy as np

__all__ = ["ValidationError", "ValidationTypeError", "SingularSystemError",
           "TrainingDivergedError", "USER_ERRORS"]


class ValidationError(ValueError):
    """An argument breaks a documented rule (its message names argument, rule and value)."""


class ValidationTypeError(ValidationError, TypeError):
    """An argument has the wrong type (its message names argument, expected and given type)."""


class SingularSystemError(np.linalg.LinAlgError, ValidationError):
    """A linear system is singular or too ill-conditioned to give a trustworthy answer.

    It is a :class:`ValidationError` too: the system is singular because of the problem
    given (a density without support, a hard-greedy policy), and the message says how
    to give one that is not.
    """


class TrainingDivergedError(ValidationError, FloatingPointError):
    """A learner's losses became non-finite: the step sizes, temperature or rewards given
    make it diverge (the message names the step, the loss and the settings to change).

    It is a :class:`ValidationError` too: the run's settings caused it, and the command
    line reports it as one line.
    """


#: What the command line reports as one line on stderr (exit status 2): the toolkit's own
#: validation errors and the operating system's (a missing file, a read-only folder).
USER_ERRORS = (ValidationError, OSError)
