"""Error types of the reachability side of quadid."""

from __future__ import annotations

from ident.errors import one_line


class ReachError(Exception):
    """Root of all errors raised by :mod:`reach`; its message is always one line (:func:`ident.errors.one_line`)."""

    def __str__(self) -> str:
        return one_line(super().__str__())


class RelaxationBoxError(ReachError):
    """A reach set left the box in which a relaxation (McCormick) is valid.

    This is a soundness error, never a verdict: the analysis result would rely
    on a bound that no longer holds.
    """


class EmptyInitialSetError(ReachError):
    """The initial set intersected with the invariants of its mode is empty."""


class SpecificationError(ReachError, ValueError):
    """A monitor or verification option is malformed."""


class ModelDomainError(ReachError):
    """A reach set left the domain on which an identified model is defined.

    Like :class:`RelaxationBoxError`, an error and never a verdict: outside its
    domain box a PWA model has no mode, so nothing can be concluded.
    """


class ModelValidationError(ReachError, ValueError):
    """A model fails a check the analysis relies on (a gap in a PWA partition, a negative bound, ...).

    Raised before any reach set is computed: "proved" on such a model would not be sound.
    """
