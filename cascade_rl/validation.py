"""Argument and tensor checks shared by every env, transform and entry point."""

from __future__ import annotations

import math
import numbers
import os

import torch

__all__ = ["check_device", "check_positive", "check_finite", "check_broadcasts", "all_finite_sum",
           "as_float_tensor", "check_memory", "machine_memory", "check_policy_tensors",
           "check_probability", "check_action", "result_number_problem", "PROBABILITY_KEYS",
           "MAX_WEIGHT", "MIN_OBS_SCALE"]

#: Keys of a result row (``sweep.json`` grid rows, ``transfer.json`` results) that are
#: probabilities.
PROBABILITY_KEYS = ("failure_probability", "safe_probability", "failure_upper",
                    "reduced_failure_upper")

#: The largest magnitude a policy weight may have (trained ones are O(1)-O(10)).
MAX_WEIGHT = 1e6
#: The smallest observation scale of a policy (``(obs - loc) / scale``; 0 divides by zero).
MIN_OBS_SCALE = 1e-6


def machine_memory() -> int:
    """This machine's physical memory in bytes (``SC_PHYS_PAGES x SC_PAGE_SIZE``)."""
    try:
        return int(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):  # not POSIX: no estimate, no refusal
        return 2**62


def check_memory(need: int, max_bytes: int, what: str, fix: str, per: str = "") -> None:
    """Refuses ``need`` bytes (an estimate) above ``max_bytes``.

    Raises:
        ValueError: ``"{what} need about X GiB{per} (allowed Y GiB): {fix}"``.

    Examples:
        >>> check_memory(3 * 2**30, 2**30, "these envs", "use fewer")
        Traceback (most recent call last):
        ...
        ValueError: these envs need about 3.0 GiB (allowed 1.0 GiB): use fewer
    """
    if need > max_bytes:
        raise ValueError(f"{what} need about {need / 2**30:.1f} GiB{per} (allowed "
                         f"{max_bytes / 2**30:.1f} GiB): {fix}")


def check_policy_tensors(state_dict: dict, path) -> None:
    """Refuses a policy's weights that are not finite, that exceed :data:`MAX_WEIGHT` in
    magnitude, or an observation scale (a ``*.scale`` buffer) below :data:`MIN_OBS_SCALE`.

    Raises:
        ValueError: naming the file and the tensor.
    """
    for name, value in state_dict.items():
        if not isinstance(value, torch.Tensor) or not value.is_floating_point():
            continue
        if not bool(torch.isfinite(value).all()):
            raise ValueError(f"policy file {path} has non-finite weights (NaN or inf) in "
                             f"{name!r}: refusing to load it")
        big = value.abs().max().item() if value.numel() else 0.0
        if big > MAX_WEIGHT:
            raise ValueError(f"policy file {path} has a weight of magnitude {big:.3g} in "
                             f"{name!r} (allowed <= {MAX_WEIGHT:g}): refusing a degenerate "
                             "policy")
        if name.split(".")[-1] == "scale" and value.numel() and (
                value.min().item() < MIN_OBS_SCALE):
            raise ValueError(f"policy file {path} has an observation scale "
                             f"{value.min().item():g} in {name!r} (allowed >= {MIN_OBS_SCALE:g}: "
                             "observations are divided by it)")


def check_probability(name: str, value) -> None:
    """Refuses a value that is not ``None`` or a number in [0, 1] (NaN refused).

    Examples:
        >>> check_probability("failure_probability", 7.5)
        Traceback (most recent call last):
        ...
        ValueError: failure_probability=7.5: a probability in [0, 1] or null is needed
    """
    if value is None:
        return
    ok = (not isinstance(value, bool) and isinstance(value, (int, float))
          and math.isfinite(value) and 0.0 <= value <= 1.0)
    if not ok:
        raise ValueError(f"{name}={value!r}: a probability in [0, 1] or null is needed")


def as_float_tensor(value, device=None, name: str = "value") -> torch.Tensor:
    """``value`` (a real number or a real tensor) as a float tensor; ``ValueError`` naming
    ``name`` and the type otherwise (a list, a string, a bool, ``None``, a complex number or
    tensor: its imaginary part would be dropped).

    Examples:
        >>> as_float_tensor([6.0], name="omega_n")
        Traceback (most recent call last):
        ...
        ValueError: omega_n must be a number or a tensor, got list [6.0]
    """
    if isinstance(value, torch.Tensor):
        if value.is_complex():
            raise ValueError(f"{name} must be real, got a {value.dtype} tensor")
    elif isinstance(value, bool) or not isinstance(value, numbers.Real):
        what = "a complex number" if isinstance(value, complex) else type(value).__name__
        raise ValueError(f"{name} must be a number or a tensor, got {what} {value!r}")
    try:
        return torch.as_tensor(value, dtype=torch.get_default_dtype(), device=device)
    except (TypeError, ValueError, RuntimeError) as err:
        raise ValueError(f"{name} must be a number or a tensor, got {type(value).__name__} "
                         f"({err})") from None


def check_device(device) -> torch.device:
    """``device`` as a ``torch.device`` this machine can run on, or ``ValueError`` naming it:
    an unparsable name, ``"meta"`` (no data), a CUDA/MPS device that is absent.

    Examples:
        >>> check_device("meta")
        Traceback (most recent call last):
        ...
        ValueError: device 'meta' is not usable: a meta tensor holds no data (use 'cpu')
    """
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError, ValueError) as err:
        raise ValueError(f"device {device!r} is not a device name ({err})") from None
    if dev.type == "meta":
        raise ValueError(f"device {str(device)!r} is not usable: a meta tensor holds no data "
                         "(use 'cpu')")
    if dev.type == "cuda":
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if count == 0 or (dev.index is not None and dev.index >= count):
            raise ValueError(f"device {str(device)!r} is not usable: this machine has {count} "
                             "CUDA device(s)")
    if dev.type == "mps" and not torch.backends.mps.is_available():
        raise ValueError(f"device {str(device)!r} is not usable: MPS is not available here")
    if dev.type not in ("cpu", "cuda", "mps"):
        try:
            torch.empty(1, device=dev)
        except (RuntimeError, AssertionError) as err:
            raise ValueError(f"device {str(device)!r} is not usable ({err})") from None
    return dev


def check_positive(name: str, value, *, allow_zero: bool = False) -> torch.Tensor:
    """Return ``value`` as a tensor, raising ``ValueError`` naming ``name`` unless all > 0.

    Args:
        name (str): the argument's name, quoted in the error.
        value (float or Tensor): the value to check (any shape).

    Keyword Args:
        allow_zero (bool): accept 0 as well (``>= 0``). Defaults to ``False``.

    Examples:
        >>> check_positive("mass", 1.0)
        tensor(1.)
        >>> check_positive("mass", -1.0)
        Traceback (most recent call last):
        ...
        ValueError: mass must be finite and > 0, got -1.0
    """
    t = as_float_tensor(value, name=name)
    ok = torch.isfinite(t) & ((t >= 0) if allow_zero else (t > 0))
    if not bool(ok.all()):
        bad = t[~ok].flatten()[0].item() if t.ndim else t.item()
        rel = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be finite and {rel}, got {bad}")
    return t


def check_action(action, shape: torch.Size, device: torch.device) -> None:
    """Refuses a step's action that is missing, not a real floating-point tensor (complex, int
    or bool), on another device than the env's or not of ``shape``; cheap (no host sync).

    Raises:
        ValueError: naming what is wrong.

    Examples:
        >>> check_action(torch.zeros(2, 1, dtype=torch.complex64), torch.Size([2, 1]), "cpu")
        Traceback (most recent call last):
        ...
        ValueError: action must be a real floating-point tensor, got torch.complex64
    """
    if not isinstance(action, torch.Tensor):
        raise ValueError(f"the step needs an \"action\" tensor {tuple(shape)}, got "
                         f"{type(action).__name__}")
    if not action.is_floating_point():
        raise ValueError(f"action must be a real floating-point tensor, got {action.dtype}")
    if action.device != device and action.device != torch.device(device):
        raise ValueError(f"action is on device {action.device}, the env runs on "
                         f"{torch.device(device)}")
    if action.shape != shape:
        raise ValueError(f"action must have shape {tuple(shape)} (the action spec's), got "
                         f"{tuple(action.shape)}")


def check_broadcasts(name: str, shape, batch: torch.Size) -> None:
    """Raise ``ValueError`` naming ``name`` unless ``shape`` broadcasts to ``batch`` (and
    stays ``batch``): a per-env parameter or gain is a scalar or ``[*B]``-shaped.

    Examples:
        >>> check_broadcasts("omega_n", (3,), torch.Size([2]))
        Traceback (most recent call last):
        ...
        ValueError: omega_n of shape (3,) does not broadcast to the batch shape (2,)
    """
    try:
        ok = torch.broadcast_shapes(tuple(shape), batch) == batch
    except RuntimeError:
        ok = False
    if not ok:
        raise ValueError(f"{name} of shape {tuple(shape)} does not broadcast to the batch "
                         f"shape {tuple(batch)}")


def check_finite(name: str, value: torch.Tensor) -> None:
    """Raise ``ValueError`` naming ``name`` and the bad batch indices if ``value`` is not finite.

    Args:
        name (str): what the tensor is (``"action"``, ``"initial state"``, ...).
        value (Tensor): ``[*B, k]``; the batch indices of rows with a NaN or inf are reported.
    """
    if bool(torch.isfinite(value.sum())):  # NaN/inf propagate into the sum: one cheap test
        return
    finite = torch.isfinite(value)
    if bool(finite.all()):  # the sum overflowed, every entry is finite
        return
    rows = (~finite).reshape(*value.shape[:-1], -1).any(-1) if value.ndim else ~finite
    idx = rows.nonzero().tolist()[:8]
    raise ValueError(f"non-finite {name} at env indices {idx} (showing up to 8)")


def all_finite_sum(*values: torch.Tensor) -> bool:
    """``True`` if the sum of every entry of ``values`` is finite (one host sync), so every
    entry is; ``False`` means a NaN/inf *or* an overflowing sum: run :func:`check_finite` on
    each to name the culprit (it passes on a mere overflow)."""
    total = values[0].sum()
    for v in values[1:]:
        total = total + v.sum()
    return bool(torch.isfinite(total))


def result_number_problem(row: dict) -> str | None:
    """What is wrong with the numbers of a result row read from a file (``None``: nothing):
    a NaN or inf (the project writes ``null`` for those), a probability
    (:data:`PROBABILITY_KEYS`) outside [0, 1], a ``failure_count`` that is not an int >= 0.

    Examples:
        >>> result_number_problem({"failure_probability": 7.5})
        'failure_probability=7.5: a probability in [0, 1] or null is needed'
        >>> result_number_problem({"return": float("nan")})
        'return=nan: a finite number or null is needed (NaN and inf are written as null)'
    """
    for k, v in row.items():
        if isinstance(v, float) and not math.isfinite(v):
            return (f"{k}={v!r}: a finite number or null is needed (NaN and inf are written "
                    "as null)")
    for k in PROBABILITY_KEYS:
        try:
            check_probability(k, row.get(k))
        except ValueError as err:
            return str(err)
    n = row.get("failure_count")
    if n is not None and (isinstance(n, bool) or not isinstance(n, int) or n < 0):
        return f"failure_count={n!r}: an int >= 0 or null is needed"
    return None
