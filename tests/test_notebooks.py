"""Both notebooks run top to bottom at their CI size, and every figure they show is a real
picture (decoded PNG with content, not a blank canvas); the replays they make are exact."""

import base64
import io
from pathlib import Path

import numpy as np
import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
from PIL import Image  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = {"01_explore_scenarios.ipynb": 5, "02_inverse_case.ipynb": 4}


def _images(nb):
    for cell in nb.cells:
        for out in cell.get("outputs", []):
            data = out.get("data", {})
            if "image/png" in data:
                yield Image.open(io.BytesIO(base64.b64decode(data["image/png"])))


def _text(nb) -> str:
    parts = []
    for cell in nb.cells:
        for out in cell.get("outputs", []):
            parts.append(out.get("text", ""))
            parts.append(out.get("data", {}).get("text/plain", ""))
    return "\n".join(parts)


def content_fraction(img) -> float:
    """Fraction of pixels that differ from the image's most common colour (the background)."""
    a = np.asarray(img.convert("RGB"), dtype=np.int16).reshape(-1, 3)
    vals, counts = np.unique(a, axis=0, return_counts=True)
    bg = vals[np.argmax(counts)]
    return float(np.mean(np.abs(a - bg).sum(axis=1) > 30))


def test_content_fraction_tells_blank_from_drawn():
    blank = Image.new("RGB", (200, 100), "white")
    assert content_fraction(blank) == 0.0
    drawn = blank.copy()
    drawn.paste((0, 0, 0), (0, 0, 100, 50))
    assert content_fraction(drawn) == pytest.approx(0.25)


@pytest.mark.parametrize("name", sorted(NOTEBOOKS))
def test_notebook_runs_and_shows_its_figures(name, tmp_path, monkeypatch):
    monkeypatch.setenv("FALLSWEEP_NOTEBOOK_SIZE", "ci")
    monkeypatch.setenv("FALLSWEEP_NOTEBOOK_OUT", str(tmp_path))
    monkeypatch.setenv("MPLBACKEND", "module://matplotlib_inline.backend_inline")
    nb = nbformat.read(ROOT / "notebooks" / name, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=1200, kernel_name="python3",
                                     resources={"metadata": {"path": str(ROOT / "notebooks")}})
    client.execute()
    images = list(_images(nb))
    assert len(images) >= NOTEBOOKS[name], f"{name}: {len(images)} figures shown"
    for img in images:
        w, h = img.size
        assert w >= 300 and h >= 200
        assert content_fraction(img) > 0.03, f"{name}: a figure is (nearly) blank"
    text = _text(nb)
    assert "exact: True" in text or "replayed exactly: True" in text
    pngs = list(tmp_path.rglob("*.png"))
    assert len(pngs) >= NOTEBOOKS[name]
    assert all(p.stat().st_size > 5000 for p in pngs)
    gifs = list(tmp_path.rglob("fall.gif"))
    assert gifs and Image.open(gifs[0]).n_frames > 5
