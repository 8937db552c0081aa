"""``bcz view`` writes a task's camera views and meshcat page; bad input is a clear error (chapter 1)."""

from __future__ import annotations

import numpy as np
from PIL import Image

from bcz_lib import commands


def test_view_writes_png_and_html(tmp_path, capsys):
    assert commands.main(["view", "knock the bottle over", "--out", str(tmp_path), "--image-size", "64"]) == 0
    png, html = (tmp_path / "knock_the_bottle_over.png"), (tmp_path / "knock_the_bottle_over.html")
    assert str(png) in capsys.readouterr().out
    image = np.asarray(Image.open(png))
    assert image.shape == (64, 64 + 85, 3) and image.std() > 5
    text = html.read_text()
    assert "<html" in text.lower() and "<script src=" not in text


def test_view_unknown_task_names_close_matches(tmp_path, capsys):
    assert commands.main(["view", "knock the botle over", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "unknown task" in err and "knock the bottle over" in err and "bcz tasks" in err
    assert not list(tmp_path.iterdir())
