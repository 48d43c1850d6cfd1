"""TorchRL transforms for cascade plants: reference-rate filter and inner loops."""

from cascade_rl.transforms.curriculum import InitialStateCurriculum
from cascade_rl.transforms.inner_loop import InnerLoop, PDController, PDInnerLoop
from cascade_rl.transforms.pi_controller import PIController, PIInnerLoop
from cascade_rl.transforms.reference_rate import ReferenceRateFilter

__all__ = [
    "InitialStateCurriculum",
    "InnerLoop",
    "PDController",
    "PDInnerLoop",
    "PIController",
    "PIInnerLoop",
    "ReferenceRateFilter",
]
