"""notebooks/evaluate.ipynb runs top to bottom (tiny sizes, CPU), so it
cannot rot: the shipped setup-1 π_H over the π_L its task.yaml names,
beside the baselines, 2 balls of 12 steps."""

import os
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")


def test_evaluation_notebook_executes(monkeypatch):
  monkeypatch.setenv("CASSIE_NOTEBOOK_TINY", "1")
  monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", os.environ["JAX_COMPILATION_CACHE_DIR"])
  nb = nbformat.read(ROOT / "notebooks" / "evaluate.ipynb", as_version=4)
  client = nbclient.NotebookClient(nb, timeout=900, kernel_name="python3",
                                   resources={"metadata": {"path": str(ROOT / "notebooks")}})
  client.execute()
  text = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []))
  from cassie_mjx import shipped  # pylint: disable=import-outside-toplevel
  entry = shipped.get(shipped.high_level(1))
  assert f"π_H: {entry.name} | π_L: {entry.low_level}" in text  # the shipped setup-1 π_H, its π_L
  for name in ("learned", "scripted", "never"):
    assert f"{name} " in text and "dodged" in text
  images = [o for c in nb.cells for o in c.get("outputs", []) if "image/png" in o.get("data", {})]
  assert len(images) >= 3  # fig2, fig4_tests, success map
  md = [o for c in nb.cells for o in c.get("outputs", []) if "text/markdown" in o.get("data", {})]
  assert md and "| test | r_0" in md[0]["data"]["text/markdown"]
