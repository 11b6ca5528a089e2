"""References: the protocol, the built-ins, the registry and the workbench's shaping of what they return."""

from workbench.errors import ReferenceProtocolError
from workbench.references.builtins import Hold, Sine
from workbench.references.protocol import ElbowSample, Reference, check_protocol, normalise
from workbench.references.registry import ENTRY_POINT_GROUP, available, make, reference_name, resolve
from workbench.references.shaping import FastReferenceLimiter, ReferenceLimiter

__all__ = ["Reference", "ReferenceProtocolError", "ReferenceLimiter", "FastReferenceLimiter", "ElbowSample",
           "normalise", "Hold", "Sine", "available", "resolve", "make", "check_protocol", "reference_name",
           "ENTRY_POINT_GROUP"]
