"""`nervo cpg`: the CSV, the summary, the plot and the user errors."""
from __future__ import annotations

import io

import numpy as np

from nervo.cli import main


def test_csv_columns_and_oscillation_summary(tmp_path, capsys):
    path = tmp_path / "u.csv"
    assert main(["cpg", "--w", "2", "--seconds", "200", "--csv", str(path)]) == 0
    text = path.read_text()
    assert text.splitlines()[0] == "t,y1,y2,out"
    data = np.loadtxt(io.StringIO(text), delimiter=",", skiprows=1)
    assert data.shape == (20001, 4)
    assert data[0, 0] == 0.0 and abs(data[0, 1] - 0.1) < 1e-4 and data[0, 2] == 0.0
    assert np.allclose(data[:, 3], data[:, 1] - data[:, 2], atol=2e-6)
    out = capsys.readouterr().out
    assert "is met" in out and "oscillates" in out and "period 22.5" in out


def test_csv_to_stdout_keeps_the_summary_on_stderr(capsys):
    assert main(["cpg", "--seconds", "1", "--csv", "-"]) == 0
    cap = capsys.readouterr()
    lines = cap.out.splitlines()
    assert lines[0] == "t,y1,y2,out" and len(lines) == 102
    assert "Matsuoka's condition" in cap.err


def test_misprinted_w_locks_and_low_w_decays(capsys):
    assert main(["cpg", "--w", "12", "--seconds", "100"]) == 0
    out = capsys.readouterr().out
    assert "NOT met" in out and "locks at +0.2857" in out
    assert main(["cpg", "--w", "1.05", "--seconds", "400"]) == 0
    out = capsys.readouterr().out
    assert "does not oscillate" in out and "decays" in out


def test_plot_writes_a_png(tmp_path):
    png = tmp_path / "u.png"
    assert main(["cpg", "--seconds", "60", "--plot", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_user_errors_exit_with_a_message(capsys, tmp_path):
    assert main(["cpg", "--tau", "0"]) == 2
    assert "argument --tau: 0 is out of range" in capsys.readouterr().err
    assert main(["cpg", "--h", "0.5", "--tau", "0.2"]) == 1
    assert "h/tau < 2" in capsys.readouterr().err
    # a folder that can be made is made; one under a file cannot be
    assert main(["cpg", "--seconds", "20", "--csv", str(tmp_path / "no" / "dir.csv")]) == 0
    assert (tmp_path / "no" / "dir.csv").read_text().startswith("t,y1,y2,out")
    (tmp_path / "f").write_text("")
    assert main(["cpg", "--csv", str(tmp_path / "f" / "dir.csv")]) == 2
    assert "argument --csv: cannot create" in capsys.readouterr().err
