"""torch's foreach Adam in one pass per tensor, bit for bit, with the soft target update fused in.

    opt = FusedAdam(net.parameters(), lr=1e-3)   # a torch.optim.Adam (foreach=True)
    opt.step()                                   # torch's Adam step, the same bits, one pass
    opt.step_and_update_targets(targets, tau)    # and target <- (1 - tau) target + tau param

torch's foreach Adam on the CPU makes 7 elementwise passes over every tensor per step (lerp_,
mul_, addcmul_, sqrt, div_, add_, addcdiv_) plus the step counters, and SB3's soft target update
two more. `fused_adam.c` does them in one pass, element by element with the same operations and
roundings in the same order as torch's CPU kernels (its comment lists them): the float32 step
counter plus one, the bias corrections in double with libm's pow as Python's ``**`` computes
them, and torch's own sqrt (with MKL, torch's sqrt of a float tensor is MKL's vmsSqrt, whose
results are not always the correctly rounded ones; the kernel calls that same function).
torch's ``fused=True`` Adam is not that: it rounds its step differently, and a seed's DDPG run
then learns differently.

Nothing is taken on trust: before a process first uses the kernel for a set of tensor sizes and
settings, it runs it beside torch's own foreach Adam and soft update on tensors of those sizes
for a few steps (`matches_torch`: gradients over 11 decades, zeros among them) and uses it only
if every parameter, moment and target is the same bit for bit. Otherwise, and wherever the
kernel does not apply (foreach not True, more than one parameter group, weight decay, amsgrad,
maximize, capturable, differentiable, a tensor hyperparameter, beta1 <= 0.5, tensors that are
not float32 contiguous CPU ones, a parameter without its gradient, the first step, which creates
the state), `step` is torch's Adam itself. `FusedAdam.fused_status()` says which runs and why.
The state (step, exp_avg, exp_avg_sq) is torch's, so state dicts load either way.
tests/rl/test_rl_fused_adam.py holds the kernel to torch on the table-4.1 networks' tensors, the
vector loops' and chunks' tails, other settings and late steps.

The library is build/host/libflaplab_adam.so (`make adam-lib`; a checkout builds it through make
the first time a process needs it, an installed flaplab carries it, setup.py).
"""

from __future__ import annotations

import ctypes
import os
import subprocess
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
import torch.optim.optimizer as _torch_optimizer

from ..paths import PACKAGE_DIR, checkout_root

#: the calling convention of fused_adam.c this module speaks (fla_adam_abi)
_ABI = 3
#: torch's mode for MKL's vector math: VML_HA | VML_FTZDAZ_OFF | VML_ERRMODE_IGNORE
_VML_MODE = 0x2 | 0x140000 | 0x100
#: where a wheel of flaplab carries the library (setup.py builds and copies it there)
PACKAGED_LIBRARY = PACKAGE_DIR / "rl" / "libflaplab_adam.so"

_lock = threading.Lock()
_kernel: tuple[Any, int | None] | None = None  # (fla_adam_step, vmsSqrt's address or None)
_kernel_error = ""
_checked: dict[tuple, bool] = {}  # (numels, hyperparameters) -> the kernel matched torch


def library_path() -> Path:
    """build/host/ of the checkout, or the packaged copy of an installed flaplab."""
    root = checkout_root()
    return PACKAGED_LIBRARY if root is None else root / "build" / "host" / PACKAGED_LIBRARY.name


def _torch_sqrt() -> int | None:
    """The address of the vmsSqrt torch's CPU sqrt calls for float tensors, if torch has MKL."""
    if not th.backends.mkl.is_available():
        return None
    try:
        lib = ctypes.CDLL(os.path.join(os.path.dirname(th.__file__), "lib", "libtorch_cpu.so"))
        return ctypes.cast(lib.vmsSqrt, ctypes.c_void_p).value
    except (OSError, AttributeError):
        return None


def _load() -> tuple[Any, int | None] | None:
    """The kernel and torch's sqrt, built through make first (once per process) in a checkout;
    None (and the reason in _kernel_error) when it cannot be had."""
    global _kernel, _kernel_error
    with _lock:
        if _kernel is not None or _kernel_error:
            return _kernel
        root = checkout_root()
        if root is not None:
            try:
                proc = subprocess.run(
                    ["make", "-s", "-C", str(root), "adam-lib"], capture_output=True, text=True
                )
                if proc.returncode != 0:
                    lines = (proc.stderr or proc.stdout).strip().splitlines() or ["?"]
                    _kernel_error = f"make adam-lib failed: {lines[-1][-300:]}"
            except OSError as exc:
                _kernel_error = f"cannot run make adam-lib: {exc}"
        path = library_path()
        if not _kernel_error:
            try:
                lib = ctypes.CDLL(str(path))
                if lib.fla_adam_abi() != _ABI:
                    _kernel_error = f"{path} is not the kernel this flaplab speaks (abi {_ABI})"
            except OSError as exc:
                _kernel_error = f"cannot load {path}: {exc}"
        if _kernel_error:
            return None
        fn = lib.fla_adam_step
        P = ctypes.c_void_p
        fn.restype = None
        D = ctypes.c_double
        fn.argtypes = [ctypes.c_size_t, P, P, ctypes.c_int, D, D, D, D, D, P, ctypes.c_longlong]
        _kernel = (fn, _torch_sqrt())
        return _kernel


_SETTINGS_OFF = ("amsgrad", "maximize", "capturable", "differentiable", "fused")


class FusedAdam(th.optim.Adam):
    """torch.optim.Adam (foreach) whose step runs fused_adam.c where it gives the same bits (see
    the module docstring), and that can fold a soft target update into the same pass."""

    def __init__(self, params: Any, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("foreach", True)
        super().__init__(params, *args, **kwargs)

    def fused_status(self) -> str:
        """'fused' when the next step runs the kernel, else why it is torch's foreach Adam."""
        why = self._why_not()
        if why:
            return f"torch's foreach Adam: {why}"
        group = self.param_groups[0]
        if not self._matches(group, 0.0):
            return "torch's foreach Adam: the kernel does not give torch's bits here"
        return "fused"

    def _why_not(self) -> str:
        """'' if the kernel applies to the next step, else the reason it does not."""
        if _load() is None:
            return _kernel_error
        if len(self.param_groups) != 1:
            return "more than one parameter group"
        group = self.param_groups[0]
        if group["foreach"] is not True:  # the kernel is the foreach implementation's
            return "foreach is not True"
        if any(group.get(k) for k in _SETTINGS_OFF):
            return "a setting the kernel does not have"
        if group["weight_decay"] != 0 or group.get("decoupled_weight_decay"):
            return "weight decay"
        lr, (beta1, beta2), eps = group["lr"], group["betas"], group["eps"]
        if not all(type(x) in (float, int) for x in (lr, beta1, beta2, eps)):
            return "a tensor hyperparameter"
        if not float(np.float32(1 - beta1)) < 0.5:
            return "beta1 <= 0.5 (lerp's other branch)"
        state = self.state
        for p in group["params"]:
            st = state.get(p)
            if not st:
                return "the first step creates the state"
            g = p.grad
            if g is None:
                return "a parameter without its gradient"
            # (torch keeps an assigned grad to its parameter's dtype, device and shape)
            if g.layout is not th.strided or not g.is_contiguous():
                return "a sparse or non-contiguous gradient"
        return ""

    def step(self, closure: Any = None) -> Any:  # type: ignore[override]
        if closure is not None or not self._fused(None, 0.0):
            return _adam_step(self, closure)
        return None

    def step_and_update_targets(self, targets: Sequence[th.Tensor], tau: float) -> None:
        """`step`, then target <- target * (1 - tau) + tau * param for each parameter (in the
        optimiser's order) and its target, as SB3's polyak_update does (mul_, then add_ with
        alpha tau); in the kernel's one pass where it applies."""
        params = [p for g in self.param_groups for p in g["params"]]
        if len(targets) != len(params):
            raise ValueError("step_and_update_targets needs one target per parameter")
        hooked = (
            self._optimizer_step_pre_hooks
            or self._optimizer_step_post_hooks
            or _torch_optimizer._global_optimizer_pre_hooks
            or _torch_optimizer._global_optimizer_post_hooks
        )
        if hooked or not self._fused(targets, tau):  # (step() runs the step hooks)
            self.step()
            with th.no_grad():
                th._foreach_mul_(list(targets), 1 - tau)
                th._foreach_add_(list(targets), params, alpha=tau)

    def _matches(self, group: dict, tau: float) -> bool:
        """Whether the kernel gave torch's bits for this group's sizes and settings (checked
        once per process and key)."""
        numels = tuple(p.numel() for p in group["params"])
        key = (numels, *map(float, (group["lr"], *group["betas"], group["eps"], tau)))
        ok = _checked.get(key)
        if ok is None:
            ok = _checked[key] = matches_torch(
                numels, group["lr"], group["betas"], group["eps"], tau
            )
        return ok

    def _fused(self, targets: Sequence[th.Tensor] | None, tau: float, check: bool = True) -> bool:
        """The kernel's step (and soft update) if it applies; False (nothing done) if not.

        What does not change from step to step (the settings, which tensors the parameters,
        moments, counters and targets are, their kinds, the check against torch) is judged once
        and kept as a plan until one of them changes; every step checks the gradients and the
        parameters' and targets' layout and takes every tensor's address afresh."""
        groups = self.param_groups
        if len(groups) != 1:
            return False
        group = groups[0]
        params: list[th.Tensor] = group["params"]
        state = self.state
        states = [state.get(p) for p in params]
        if not all(states):
            return False  # the first step creates the state
        grads = [p.grad for p in params]
        if any(g is None for g in grads):
            return False
        fixed = [
            *params,
            *(s["exp_avg"] for s in states),  # type: ignore[index]
            *(s["exp_avg_sq"] for s in states),  # type: ignore[index]
            *(s["step"] for s in states),  # type: ignore[index]
            *(targets or ()),
        ]
        settings = (tau, check, *(group.get(k) for k in _PLAN_SETTINGS))
        plan = self.__dict__.get("_fused_plan")
        if (
            plan is None
            or plan[0] != settings
            or len(plan[1]) != len(fixed)
            or not all(a is b for a, b in zip(plan[1], fixed, strict=True))
        ):
            ok = not self._why_not() and _fusable(fixed, len(params))
            ok = ok and (not check or self._matches(group, tau))
            numels = [p.numel() for p in params]
            plan = (settings, fixed, ok, numels, (ctypes.c_int64 * len(params))(*numels))
            self.__dict__["_fused_plan"] = plan
        if not plan[2]:
            return False
        n = len(params)
        outer = [*params, *(targets or ())]
        for t, numel in zip(outer, plan[3] * 2, strict=False):
            if t.numel() != numel or not t.is_contiguous():
                return False
        for g in grads:  # (torch keeps an assigned gradient to its parameter's dtype and shape)
            if g.layout is not th.strided or not g.is_contiguous():  # type: ignore[union-attr]
                return False
        ptrs = [t.data_ptr() for t in fixed]
        ptrs[n:n] = [g.data_ptr() for g in grads]  # type: ignore[union-attr]
        fn, sqrt_fn = _load()  # type: ignore[misc]
        lr, (beta1, beta2), eps = group["lr"], group["betas"], group["eps"]
        fn(
            n,
            plan[4],
            (ctypes.c_void_p * len(ptrs))(*ptrs),
            targets is not None,
            lr,
            beta1,
            beta2,
            eps,
            tau,
            sqrt_fn,
            _VML_MODE,
        )
        return True


#: the group settings a plan is made for (any change makes a new plan)
_PLAN_SETTINGS = (
    "lr",
    "betas",
    "eps",
    "weight_decay",
    "foreach",
    "amsgrad",
    "maximize",
    "capturable",
    "differentiable",
    "fused",
    "decoupled_weight_decay",
)


def _adam_step(opt: FusedAdam, closure: Any = None) -> Any:
    """torch's Adam.step itself, without the step hooks: torch wraps an optimiser class's step
    with its hooks when it makes the first instance of the class, so through super() a
    FusedAdam's hooks (already run by FusedAdam.step's own wrapper) would run twice."""
    step = th.optim.Adam.step
    if getattr(step, "hooked", False):
        step = step.__wrapped__  # type: ignore[attr-defined]
    return step(opt, closure)


def _fusable(fixed: list[th.Tensor], n: int) -> bool:
    """Whether the kernel can take these tensors (parameters, moments, step counters, targets;
    n of each): all float32 on the CPU, the step counters of one element, the others contiguous
    and of their parameter's shape."""
    params = fixed[:n]
    arrays = [*fixed[: 3 * n], *fixed[4 * n :]]
    return (
        all(t.dtype == th.float32 and t.device.type == "cpu" for t in fixed)
        and all(t.is_contiguous() and t.shape == params[i % n].shape for i, t in enumerate(arrays))
        and all(t.numel() == 1 for t in fixed[3 * n : 4 * n])
    )


def matches_torch(
    numels: Sequence[int],
    lr: float,
    betas: tuple[float, float],
    eps: float,
    tau: float,
    steps: int = 6,
    seed: int = 0,
    start_step: float = 1.0,
) -> bool:
    """Whether the kernel gives torch's foreach Adam and soft update bit for bit on tensors of
    these sizes and settings, over `steps` steps after torch's first (which creates the state;
    its step counters are then set to `start_step`), with gradients drawn over 11 decades,
    zeros among them."""
    kernel = _load()
    if kernel is None:
        return False
    gen = th.Generator().manual_seed(seed)
    init = [th.randn(n, generator=gen) * 0.1 for n in numels]
    nets = [[p.clone().requires_grad_(True) for p in init] for _ in range(2)]
    targets = [[p.clone() for p in init] for _ in range(2)]
    ref = th.optim.Adam(nets[0], lr=lr, betas=betas, eps=eps, foreach=True)
    ours = FusedAdam(nets[1], lr=lr, betas=betas, eps=eps)
    for k in range(steps + 1):
        for i, n in enumerate(numels):
            scale = 10.0 ** th.randint(-8, 3, (1,), generator=gen).item()
            g = th.randn(n, generator=gen) * scale
            g[th.rand(n, generator=gen) < 0.05] = 0.0
            nets[0][i].grad, nets[1][i].grad = g.clone(), g.clone()
        with th.no_grad():
            ref.step()
            th._foreach_mul_(targets[0], 1 - tau)
            th._foreach_add_(targets[0], nets[0], alpha=tau)
        if k == 0:  # torch's first step creates the state
            ours.step_and_update_targets(targets[1], tau)
            for opt in (ref, ours):
                for st in opt.state.values():
                    st["step"].fill_(start_step)
        else:
            with th.no_grad():
                if not ours._fused(targets[1], tau, check=False):
                    return False
    a, b = (
        [*net, *tgt, *(opt.state[p][name] for p in net for name in ("exp_avg", "exp_avg_sq"))]
        for net, tgt, opt in ((nets[0], targets[0], ref), (nets[1], targets[1], ours))
    )
    return all(
        th.equal(x.detach().view(th.int32), y.detach().view(th.int32))
        for x, y in zip(a, b, strict=True)
    )
