"""The epoch line a person watches: every figure once, signs as they are."""

import io

from mopac_core.logger import progress_line


def test_progress_line_shows_the_mpr_improvement_with_its_sign():
    row = {"epoch": 3, "env_steps": 750, "eval/return": 1.5, "eval/return_std": 0.25,
           "model/holdout_mse": 0.0123, "sac/q_loss": 0.5, "sac/alpha": 0.1,
           "mpr/improvement": -0.14, "time/wall": 60.0, "time/sps": 12.5}
    out = io.StringIO()
    progress_line(row, 5000, out)
    line = out.getvalue().strip()
    assert line.startswith("epoch   3 | steps 750/5000 | eval      1.5 +- 0.2")
    assert "| mpr -0.14 |" in line and "+-0.14" not in line
    out = io.StringIO()
    progress_line({**row, "mpr/improvement": 0.2}, 5000, out)
    assert "| mpr +0.2 |" in out.getvalue()


def test_progress_line_shows_only_what_the_row_holds():
    out = io.StringIO()
    progress_line({"epoch": 2, "env_steps": 150, "updates": 50, "sac/q_loss": 0.75,
                   "sac/alpha": 0.985, "time/wall": 2.4}, 0, out)
    assert out.getvalue() == "epoch   2 | steps 150 | updates 50 | q 0.75 alpha 0.985 | 2 s\n"
