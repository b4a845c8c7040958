"""What the identification tells its user (layer ``ident``): the warning classes and the
one collector that records each message in the result and issues it as a Python warning.

Every entry of :attr:`pfpa_blocks.ident.identify.IdentificationResult.warnings` is also
issued, once, as a warning of a subclass of :class:`IdentificationWarning`, so a script
sees it (``warnings.simplefilter("error", IdentificationWarning)`` turns every one of them
into an exception) and a test can ask for one class.
"""
from __future__ import annotations

import warnings


class IdentificationWarning(UserWarning):
    """Base class of everything the identification warns about."""


class IdentifiabilityWarning(IdentificationWarning):
    """A parameter is poorly determined by the data (the rule of ``docs/identify.md``)."""


class SensorCheckWarning(IdentificationWarning):
    """A sensor reads off at a known state (the potentiometer's zero, the atmosphere)."""


class ResidualWarning(IdentificationWarning):
    """The model does not explain the data down to the sensor noise (residual rms)."""


class BranchSplitWarning(IdentificationWarning):
    """The fill and vent discharge coefficients differ; the rig model file holds one."""


class ValidationWarning(IdentificationWarning):
    """The model is not checked on held-out data."""


class ConsistencyWarning(IdentificationWarning):
    """A fitted value is far (beyond 3 standard errors) from its own measurement."""


class DeadTimeLimitWarning(IdentificationWarning):
    """The dead time came out at the largest value the profile tries."""


class ModelStructureWarning(IdentificationWarning):
    """The residual analysis rejects the model structure (residuals correlated in time or
    with the command): the model lacks a dynamic of the rig."""


class Notes(list):
    """The result's warnings: a list of str that issues each message as it is added."""

    def add(self, message: str, category: type = IdentificationWarning,
            stacklevel: int = 3) -> None:
        """Record ``message`` and issue it as a warning of ``category``."""
        if not issubclass(category, IdentificationWarning):
            raise ValueError(f"category={category!r} is not an IdentificationWarning subclass")
        self.append(message)
        warnings.warn(message, category, stacklevel=stacklevel)
