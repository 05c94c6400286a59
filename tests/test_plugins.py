"""Plugins by entry point, and the progress bar."""

import io
import sys
import warnings

import numpy as np

from tuning.objectives import _wrap as wrap_objective
from tuning.progress import ProgressBar
from tuning.registry import Registry


def _fake_distribution(tmp_path, entry_points):
    """A package on sys.path that declares entry points (as an installed one would)."""
    dist = tmp_path / "fakeplugin-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: fakeplugin\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(entry_points)
    (tmp_path / "fakeplugin_mod.py").write_text(
        "import numpy as np\n"
        "def double_ise(response):\n"
        "    '''Twice the ISE.'''\n"
        "    return 2 * response['ise']\n"
    )
    sys.path.insert(0, str(tmp_path))


def test_entry_point_objective_is_found_and_broken_one_warns(tmp_path, monkeypatch):
    _fake_distribution(
        tmp_path,
        "[tuning.objectives]\ndouble = fakeplugin_mod:double_ise\nbroken = no_such_module:f\n",
    )
    try:
        reg = Registry("objective", "tuning.objectives", wrap_objective)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            names = reg.names()
        assert "double" in names and "broken" not in names
        messages = [str(w.message) for w in caught]
        assert any("broken" in m and "failed to load" in m for m in messages)
        obj = reg.get("double")
        assert obj.summary == "Twice the ISE."

        class R:
            size = 2

            def __getitem__(self, k):
                return np.array([1.0, 3.0])

        assert obj(R()).tolist() == [2.0, 6.0]
    finally:
        sys.path.remove(str(tmp_path))


class _Tty(io.StringIO):
    def isatty(self):
        return True


class _P:
    def __init__(self, n):
        self.n_evals = n
        self.best_cost = 1.5e-3


def test_progress_bar_draws_on_a_terminal_only():
    tty, pipe = _Tty(), io.StringIO()
    for stream in (tty, pipe):
        bar = ProgressBar(100, stream, min_interval=0.0)
        bar(_P(50))
        bar(_P(100))
        bar.close()
    assert "50/100 evals" in tty.getvalue() and "best 0.0015" in tty.getvalue()
    assert "100/100" in tty.getvalue() and tty.getvalue().endswith("\n")
    assert pipe.getvalue() == ""
