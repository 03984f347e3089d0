"""The figure command writes the report's Figs. 1, 2 and 4 as PNG."""

import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.graph

REPO = Path(__file__).resolve().parents[1]
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _figures(*args):
    """The figure command in a fresh process, with this process's environment (env.sh's)."""
    return subprocess.run([sys.executable, "-m", "abs_mapping.figures", *args], cwd=REPO,
                          capture_output=True, text=True, timeout=240)


def test_figure_command_writes_three_png_files(tmp_path):
    out = tmp_path / "figures"
    result = _figures("--out", str(out))
    assert result.returncode == 0, result.stderr
    written = sorted(out.iterdir())
    assert [p.name for p in written] == ["fig1_mu_slip_fixed_omega.png",
                                         "fig2_mu_slip_several_theta.png",
                                         "fig4_optimal_slip_surface.png"]
    assert result.stdout.split() == [str(p) for p in written]
    for path in written:
        data = path.read_bytes()
        assert data.startswith(PNG_SIGNATURE)
        width = int.from_bytes(data[16:20], "big")
        height = int.from_bytes(data[20:24], "big")
        assert width >= 600 and height >= 400
        assert len(data) > 30_000  # curves and surfaces, not an empty canvas


def test_figure_command_refuses_a_missing_weights_file(tmp_path):
    result = _figures("--out", str(tmp_path / "figures"), "--weights", str(tmp_path / "none.npz"))
    assert result.returncode == 1
    assert "not found" in result.stderr and "train_mapping --out" in result.stderr
    assert not (tmp_path / "figures").exists()
