"""Variants of the compiled time-stepping kernels of `tuning._step`, cached on disk.

Two kernels: `kernel` (``step_batch``, the exact linear path) and `sampled`
(``step_sampled``, the sampled-data path with a digital PID, limits, anti-windup and a delay
line); they share the criteria code of the template.

S discretised loops are stepped at once with the criteria accumulated on the fly. Candidates
are laid out last (arrays of shape (n, n, S)) and processed in blocks of B lanes: the innermost
loops run over the contiguous candidates of a block and vectorise, and the block's matrices
stay in the L1 cache for the whole horizon (the sampled-data kernel's process is the same
for every candidate and is given once, (n, n)). The state dimension is a compile-time constant of
each variant, so that the short loops over states unroll: about 4× faster than a kernel with
the dimension known only at run time (measured while writing it: 1,500 against 5,900
candidates/s for the state update alone, one core). A variant is a tagged tuple,
``("linear", n, B, M)`` (M input columns; the dense form), ``("modal", n, B, M)`` (the same
kernel stepping a loop's modal form, `tuning.modal`, 1.6× as fast) or ``("sampled", n, B)``;
its module is a copy of ``_step.py`` with the constants N, B, M, MODAL replaced (the sampled
kernel lives in the M = 2 copy), written to ``$TUNING_CACHE_DIR`` (default
``~/.cache/tuning``) and compiled by numba with ``cache=True``: once per machine, not per
process.

A cold cache costs about 1.4 s of compiling per variant on the development machine (numba's
typing and lowering about 0.8 s, LLVM about 0.6 s; the first compile of a process about 0.5 s
more), and a command needs several (`tuning simulate configs/paper.toml`: four; `tuning tune`:
six, with the 32-lane variant of `spans`). So that a first run does not pay them one after
the other:

- `prepare` (called by the CLI before it simulates) finds which variants a command will need
  and, when some are missing from the cache, says so once on stderr and starts helper
  processes that compile them in the background, last needed first, while this process
  compiles the first needed on demand and goes on working;
- a lock file per variant makes every process (this one, the helpers, joblib's workers, the
  cells of `tuning compare`) wait for a variant another process is compiling and then load
  it from the cache, instead of compiling it a second time.
"""

from __future__ import annotations

import atexit
import hashlib
import importlib.util
import math
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
import uuid
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from functools import cache
from pathlib import Path
from types import ModuleType
from typing import Any

from numba import types as nbt
from numba.core import event as nb_event

from tuning import _step
from tuning._step import (  # noqa: F401  (re-exported: rows of the kernel's output)
    IAE,
    IAE_LOAD,
    ISE,
    ITAE,
    ITSE,
    N_OUT,
    T10,
    T90,
    T100,
    TPEAK,
    TSETTLE,
    UMAX,
    USQ,
    YFINAL,
    ZMAX,
)


def block_size(S: int) -> int:
    """Lanes per block for a batch of S candidates: 1, 4 or 16.

    Measured on scenario 1 (kernel alone, one core): 1 lane ~1,100 candidates/s; 4 lanes
    ~1,300 at S = 4; 16 lanes ~3,700 at S >= 16, as fast as 32 and faster than 8.
    """
    if S == 1:
        return 1
    return 4 if S <= 4 else 16


#: lanes of the wide blocks of a linear batch of at least as many candidates (see `spans`)
WIDE = 32


def spans(S: int) -> list[tuple[int, int, int]]:
    """How the linear kernel steps a batch of S candidates: ``(start, stop, block)`` per call.

    From S = `WIDE` on, the first ``WIDE·(S // WIDE)`` candidates in blocks of `WIDE` lanes
    and the rest in blocks of 16 (padded); below, one call with `block_size`. Measured on the
    development machine (``benchmarks/kernel_speed.py``, 7 states, one core): 32 lanes step a
    candidate in 5.3 ns a sample against 5.9 ns with 16; wider is slower again (64: 5.7 ns).
    Each lane does the same operations in the same order whatever the block's width (a
    multiple of every vector width), so the split changes no number.
    """
    wide = WIDE * (S // WIDE)
    if wide == 0:
        return [(0, S, block_size(S))]
    return [(0, wide, WIDE)] + ([(wide, S, 16)] if wide < S else [])


#: the one signature every linear variant is compiled for (what `tuning.simulation` passes):
#: ``step_batch(phi, gam, cy, dy, cu, du, w, r, dt, norm, band, k_load, out, y_traj, u_traj)``
#: (the scenario's samples ``w`` and ``r`` are read-only arrays)
_A1, _A2, _A3 = (nbt.Array(nbt.float64, d, "C") for d in (1, 2, 3))
_R1, _R2 = (nbt.Array(nbt.float64, d, "C", readonly=True) for d in (1, 2))
_F, _I = nbt.float64, nbt.int64
SIGNATURE = (_A3, _A3, _A2, _A2, _A2, _A2, _R2, _R1, _F, _F, _F, _I, _A2, _A2, _A2)

#: the signature of the sampled-data kernel: ``step_sampled(phi, gv, gw, cy, dyv, dyw, cu,
#: duv, duw, cm, dmv, dmw, ctrl, w, r, noise, lim, aw, d, m, dt, norm, band, k_load, out,
#: y_traj, u_traj)``
#: (the process's matrices once, without a candidate axis: the same for every candidate)
SIGNATURE_SAMPLED = (
    (_A2, _A1, _A2)  # phi, gv, gw
    + (_A1, _F, _A1) * 3  # cy, dyv, dyw; cu, duv, duw; cm, dmv, dmw
    + (_A2, _R2, _R1, _R1, _A1)  # ctrl, w, r, noise, lim
    + (_I, _I, _I, _F, _F, _F, _I)  # aw, d, m, dt, norm, band, k_load
    + (_A2, _A2, _A2)  # out, y_traj, u_traj
)

#: the function of `tuning._step` and its signature, per kind of variant
KINDS = {
    "linear": ("step_batch", SIGNATURE),
    "modal": ("step_batch", SIGNATURE),
    "sampled": ("step_sampled", SIGNATURE_SAMPLED),
}

#: a variant: ("linear", n, block, m), ("modal", n, block, m) or ("sampled", n, block)
Variant = tuple

#: compile time of one variant, s, for the estimate on stderr (measured on the development
#: machine: 1.3–1.9 s per variant, plus about 0.5 s for the first compile of a process)
SECONDS_PER_VARIANT = 1.5

#: a lock older than this is abandoned (its holder was killed, or lives on another host), s
STALE_LOCK_S = 600.0

_TREE = "TUNING_KERNEL_TREE"  # names the process tree, so that it prints the notice once
_ROOT = _TREE not in os.environ
if _ROOT:  # children (helpers, joblib's workers) inherit it from the process environment
    os.environ[_TREE] = f"{os.getpid()}-{uuid.uuid4().hex[:8]}"

_helpers: list[subprocess.Popen] = []
_planned: set[Variant] = set()  # variants `prepare` has already seen in this process


@cache
def _cache_dir() -> Path:
    """The directory of the variant files; a new temporary one if it cannot be written."""
    path = _base_dir()
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / f".probe-{os.getpid()}"
        probe.write_text("")
        probe.unlink()
        return path
    except OSError:
        return Path(tempfile.mkdtemp(prefix="tuning-kernels-"))


def _base_dir() -> Path:
    base = os.environ.get("TUNING_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "tuning"
    )
    return Path(base) / "kernels"


@cache
def _module(n: int, block: int, m: int = 2, modal: int = 0) -> ModuleType:
    """The template with the constants (n, block, m, modal) as an imported module, not compiled."""
    template = Path(_step.__file__).read_text(encoding="utf-8")
    text = (
        template.replace("\nN = 7  #", f"\nN = {int(n)}  #", 1)
        .replace("\nB = 16  #", f"\nB = {int(block)}  #", 1)
        .replace("\nM = 2  #", f"\nM = {int(m)}  #", 1)
        .replace("\nMODAL = 0  #", f"\nMODAL = {int(modal)}  #", 1)
    )
    digest = hashlib.sha256(text.encode()).hexdigest()[:12]
    tag = "_modal" if modal else ""
    name = f"tuning_step_n{n}_b{block}_m{m}{tag}_{digest}"
    path = _cache_dir() / f"{name}.py"
    if not path.exists():
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # numba's on-disk cache re-imports the module by name
    spec.loader.exec_module(module)
    return module


@cache
def kernel(n: int, block: int = 16, m: int = 2, modal: bool = False) -> Callable[..., None]:
    """The linear kernel ``step_batch`` for ``n`` states, ``block`` lanes, ``m`` inputs.

    See `tuning._step`; called with the arguments of `SIGNATURE` (with ``modal``, ``phi``
    holds the entries of a modal form, see `tuning.modal`). Compiled before it is returned:
    loaded from the on-disk cache, or compiled here (and cached), or, while another process
    holds the variant's lock, loaded once that process has compiled it.
    """
    return _function(("modal" if modal else "linear", n, block, m))


@cache
def sampled(n: int, block: int = 16) -> Callable[..., None]:
    """The sampled-data kernel ``step_sampled`` for a process of ``n`` states, ``block`` lanes.

    See `tuning._step`; called with the arguments of `SIGNATURE_SAMPLED`; compiled, cached
    and locked as `kernel`.
    """
    return _function(("sampled", n, block))


def _parts(variant: Variant) -> tuple[ModuleType, str, tuple]:
    """The module, function name and signature of a variant."""
    kind, n, block, *rest = variant
    name, sig = KINDS[kind]
    return _module(n, block, *rest, modal=int(kind == "modal")), name, sig


def load(todo: Iterable[Variant]) -> None:
    """Compile or load the variants ``todo`` in this process now (waiting for a lock's holder).

    Called before worker processes are forked (`tuning.simulation._shared`), so that they
    inherit the loaded code instead of each loading it again (numba's first load in a
    process costs about 0.2 s, and in a child just forked, more).
    """
    for variant in todo:
        _ensure(variant, wait=True)


def _function(variant: Variant) -> Callable[..., None]:
    module, name, _ = _parts(variant)
    _ensure(variant, wait=True)
    return getattr(module, name)


def _cached(variant: Variant) -> bool | None:
    """Whether numba's cache holds the variant for this machine; None if it cannot tell.

    Reads numba's index without loading the code (numba's own, private, cache objects:
    None if a numba version has changed them).
    """
    try:
        module, name, sig = _parts(variant)
        disp = getattr(module, name)
        cache_ = disp._cache
        key = cache_._index_key(sig, disp.targetctx.codegen())
        return key in cache_._cache_file._load_index()
    except Exception:  # noqa: BLE001  (anything from numba's internals: cannot tell)
        return None


def _ensure(variant: Variant, wait: bool) -> bool:
    """Compile (or load) the variant in this process; False if not done (lock held, no wait)."""
    module, name, sig = _parts(variant)
    disp = getattr(module, name)
    if tuple(sig) in disp.overloads:
        return True
    if _cached(variant):
        disp.compile(sig)  # loads it
        return True
    with _locked(Path(module.__file__).with_suffix(f".{name}.lock"), wait) as got:
        if got:
            disp.compile(sig)  # loads it if the lock's previous holder compiled it
        return got


@contextmanager
def _locked(path: Path, wait: bool) -> Iterator[bool]:
    """Hold the lock file ``path``; yields False when another process holds it and not ``wait``.

    A lock whose holder is dead (same host) or that is older than `STALE_LOCK_S` is removed.
    Where no lock file can be made at all (a read-only directory), yields True unlocked.
    """
    while True:
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            if _stale(path):
                path.unlink(missing_ok=True)
                continue
            if not wait:
                yield False
                return
            for h in _helpers:
                h.poll()  # reap a helper that died, so that its lock shows as stale
            time.sleep(0.05)
            continue
        except OSError:
            yield True
            return
        try:
            os.write(fd, f"{socket.gethostname()} {os.getpid()}".encode())
        finally:
            os.close(fd)
        try:
            yield True
        finally:
            path.unlink(missing_ok=True)
        return


def _stale(path: Path) -> bool:
    """Whether the lock ``path`` was left by a dead process (or is older than `STALE_LOCK_S`)."""
    try:
        host, pid = path.read_text().split()
        age = time.time() - path.stat().st_mtime
    except (OSError, ValueError):
        return False  # just removed, or not written yet: look again
    if age > STALE_LOCK_S:
        return True
    if host != socket.gethostname():
        return False
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return True
    except (OSError, ValueError):
        return False
    return False


def _notice(n_missing: int | None = None, parallel: int = 1) -> None:
    """Say on stderr, once per process tree and only on a terminal, that kernels compile.

    Only on a terminal, like the progress bar: logs and pipes stay clean, and a bad input
    still gives exactly one line on stderr.
    """
    stream = sys.stderr
    if stream is None or not getattr(stream, "isatty", lambda: False)():
        return
    marker = _cache_dir() / f".notice-{os.environ.get(_TREE, os.getpid())}"
    try:
        os.close(os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644))
    except FileExistsError:
        return
    except OSError:
        pass
    if n_missing:
        s = SECONDS_PER_VARIANT * math.ceil(n_missing / parallel) + 0.5
        about = f"about {max(1, round(s))} s"
    else:
        about = f"about {SECONDS_PER_VARIANT:g} s per kernel"
    print(
        f"tuning: compiling the simulation kernels for this machine (once, {about})...",
        file=stream,
        flush=True,
    )


class _CompileListener(nb_event.Listener):
    """Numba's compile events: the notice when a variant is really compiled, wherever."""

    def on_start(self, event: nb_event.Event) -> None:
        disp = (event.data or {}).get("dispatcher")
        name = getattr(getattr(disp, "py_func", None), "__module__", "") or ""
        if name.startswith("tuning_step_"):
            _notice()

    def on_end(self, event: nb_event.Event) -> None:
        pass


nb_event.register("numba:compile", _CompileListener())


def _cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def variants(
    loop: Any,
    controllers: Iterable[tuple[Any, Any]] = (),
    *,
    tuned: Any = None,
    batch: int = 16,
    m: int = 2,
    extra: Iterable[Variant] = (),
) -> list[Variant]:
    """The kernel variants that simulating these controllers on ``loop`` uses.

    A variant is a tuple tagged with its kind: ``("linear", n, block, m)`` (the dense form)
    or ``("modal", n, block, m)`` (`tuning.modal`) for `kernel`,
    ``("sampled", n, block)`` for `sampled`.

    Parameters
    ----------
    loop : tuning.loop.Loop
    controllers : iterable of (PID or IMC, Gains or None)
        Controllers simulated one at a time (S = 1), e.g. a config's controllers, each on
        its own path.
    tuned : PID, optional
        The structure of a PID being tuned: its batches and its final response (on the
        sampled-data path when `tuning.simulation.sampled` says so, with the process's
        ``loop.process().A.shape[0]`` states).
    batch : int
        Candidates per batch of the tuner (1 for the tuning rules).
    m : int
        Input columns of the linear path (2: set-point and road; 3 or 4 with load, noise).
    extra : iterable of variant tuples
        Further variants the caller knows it will need, appended after those found.

    Returns
    -------
    list of tuple
        In the order they are first needed, without repeats.
    """
    from tuning.controllers import IMC  # here: tuning.simulation imports this module
    from tuning.simulation import batches, sampled

    found: list[Variant] = []

    def process_states() -> int:
        return int(loop.process().A.shape[0])

    if tuned is not None:
        if sampled(loop, tuned):
            n = process_states()
            found += [("sampled", n, block_size(batch)), ("sampled", n, 1)]
        else:  # the modal form, which the candidates of a batch take but rare ones
            (_, b), *_ = batches(loop, tuned, [[1.0, 1.0, 1.0]])  # kc, ti, td: a full PID
            n = b.A.shape[1]
            found += [("modal", n, block_size(batch), m), ("modal", n, 1, m)]
            if block_size(batch) == 16:  # batches of a tuner: of WIDE or more, mostly
                found.insert(0, ("modal", n, WIDE, m))
    for controller, gains in controllers:
        if sampled(loop, controller):
            if not isinstance(controller, IMC):  # an IMC there is an error, not a kernel
                found.append(("sampled", process_states(), 1))
            continue
        K = None if gains is None else gains.as_row()[None]
        for _, b in batches(loop, controller, K):
            found.append((_form(b), b.A.shape[1], 1, m))
    found += [tuple(v) for v in extra]
    return list(dict.fromkeys(found))


def _form(batch: Any) -> str:
    """The kind of linear variant a single system steps with: "modal", or "linear" (dense).

    The choice does not depend on the step (`tuning.modal.modal_basis` decides by the
    eigenvectors' condition and the decay), so any step will do here. An unstable system,
    which is not stepped at all, gets "linear".
    """
    from tuning.modal import modal_form

    return "modal" if modal_form(batch, 0.01).ok[0] else "linear"


def prepare(
    loop: Any,
    controllers: Iterable[tuple[Any, Any]] = (),
    *,
    tuned: Any = None,
    batch: int = 16,
    m: int = 2,
    extra: Iterable[Variant] = (),
) -> None:
    """Make ready the kernel variants a command will need (see `variants` for the parameters).

    Costs a few index reads when they are all cached. Otherwise: says once on stderr that
    kernels are being compiled, and starts helper processes (one core less than this
    process may use) that compile the missing variants in the background, the last needed
    first; this process compiles the variants no helper has started when it needs them.
    Returns at once; never raises for a failed helper (the variant is then compiled here).
    """
    try:
        _prepare(variants(loop, controllers, tuned=tuned, batch=batch, m=m, extra=extra))
    except Exception:  # noqa: BLE001  (a pre-compile is an optimisation, never an error)
        pass


def _spec(variant: Variant) -> str:
    """A variant as a command-line word of a helper: ``linear:7x16x2``, ``sampled:5x16``."""
    kind, *numbers = variant
    return f"{kind}:" + "x".join(str(int(v)) for v in numbers)


def _unspec(word: str) -> Variant:
    kind, numbers = word.split(":")
    if kind not in KINDS:
        raise ValueError(f"unknown kernel kind {kind!r}")
    return (kind, *(int(v) for v in numbers.split("x")))


def _prepare(todo: list[Variant]) -> None:
    todo = [v for v in todo if v not in _planned]
    _planned.update(todo)
    state = {v: _cached(v) for v in todo}
    missing = [v for v in todo if state[v] is False]
    if not missing:
        return
    helpers = min(_cpus(), len(missing)) - 1
    if _cache_dir() != _base_dir():  # a private temporary cache: helpers would not see it
        helpers = 0
    _notice(len(missing), helpers + 1)
    last_first = missing[::-1]
    for i in range(helpers):
        k = i * len(last_first) // helpers
        order = last_first[k:] + last_first[:k]
        args = [_spec(v) for v in order]
        code = "import sys; from tuning._kernel import _compile; _compile(sys.argv[1:])"
        try:
            _helpers.append(
                subprocess.Popen(
                    [sys.executable, "-c", code, *args],
                    stdin=subprocess.DEVNULL,
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                )
            )
        except OSError:
            break


def _compile(specs: list[str]) -> None:
    """A helper process: compile the variants (``linear:NxBxM``, ``sampled:NxB``) not cached."""
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # release the lock on terminate
    for word in specs:
        variant = _unspec(word)
        if _cached(variant) is False:
            _ensure(variant, wait=False)


@atexit.register
def _stop_helpers() -> None:
    """At exit: stop the helpers still compiling (a variant this run did not need)."""
    for h in _helpers:
        if h.poll() is None:
            h.terminate()
    for h in _helpers:
        try:
            h.wait(timeout=2.0)
        except subprocess.TimeoutExpired:
            h.kill()
    if _ROOT:
        try:
            (_base_dir() / f".notice-{os.environ.get(_TREE)}").unlink(missing_ok=True)
        except OSError:
            pass
