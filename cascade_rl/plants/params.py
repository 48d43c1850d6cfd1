"""The base of a plant's physical parameters: validated tensors, moved to a device together."""

from __future__ import annotations

from dataclasses import dataclass, fields

from cascade_rl.validation import check_positive

__all__ = ["PlantParams"]


@dataclass
class PlantParams:
    """A plant's parameters: each field a float or a tensor broadcastable to the batch shape,
    stored as a float tensor; every field must be finite and > 0, the fields named in
    ``nonnegative`` (``noise_std`` by default) >= 0. Subclasses only declare their fields."""

    #: fields that may be 0
    nonnegative = ("noise_std",)

    def __post_init__(self):
        for f in fields(self):
            value = check_positive(f.name, getattr(self, f.name),
                                   allow_zero=f.name in self.nonnegative)
            setattr(self, f.name, value)

    def to(self, device):
        """A copy with every field on ``device``."""
        return type(self)(**{f.name: getattr(self, f.name).to(device) for f in fields(self)})
