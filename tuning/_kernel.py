"""Variants of the compiled time-stepping kernel of `tuning._step`, cached on disk.

S discretised loops are stepped at once with the criteria accumulated on the fly. Candidates
are laid out last (arrays of shape (n, n, S)) and processed in blocks of B lanes: the innermost
loops run over the contiguous candidates of a block and vectorise, and the block's matrices
stay in the L1 cache for the whole horizon. The state dimension is a compile-time constant of
each variant, so that the short loops over states unroll: about 4× faster than a kernel with
the dimension known only at run time (measured while writing it: 1,500 against 5,900
candidates/s for the state update alone, one core). Each variant (n, B) is a copy of
``_step.py`` with its constants replaced, written to ``$TUNING_CACHE_DIR`` (default
``~/.cache/tuning``) and compiled by numba with ``cache=True``: once per machine, not per process.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import sys
import tempfile
from collections.abc import Callable
from functools import cache
from pathlib import Path

from tuning import _step
from tuning._step import (  # noqa: F401  (re-exported: rows of the kernel's output)
    IAE,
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


def _cache_dir() -> Path:
    base = os.environ.get("TUNING_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "tuning"
    )
    path = Path(base) / "kernels"
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / f".probe-{os.getpid()}"
        probe.write_text("")
        probe.unlink()
        return path
    except OSError:
        return Path(tempfile.mkdtemp(prefix="tuning-kernels-"))


@cache
def kernel(n: int, block: int = 16) -> Callable[..., None]:
    """The kernel variant for loops of ``n`` states and ``block`` lanes (see `tuning._step`)."""
    template = Path(_step.__file__).read_text(encoding="utf-8")
    text = template.replace("\nN = 7  #", f"\nN = {int(n)}  #", 1).replace(
        "\nB = 16  #", f"\nB = {int(block)}  #", 1
    )
    digest = hashlib.sha256(text.encode()).hexdigest()[:12]
    name = f"tuning_step_n{n}_b{block}_{digest}"
    path = _cache_dir() / f"{name}.py"
    if not path.exists():
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # numba's on-disk cache re-imports the module by name
    spec.loader.exec_module(module)
    return module.step_batch
