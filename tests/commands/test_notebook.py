"""The notebook helpers in ilc_opt.commands.notebook: repo_root, notebook_size and show."""

from __future__ import annotations

import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ilc_opt.commands.notebook import FIGDIR_ENV, SIZE_ENV, notebook_size, repo_root, show
from ilc_opt.errors import ValueRangeError


def _figure() -> Figure:
    fig = Figure(figsize=(2.0, 1.5))
    FigureCanvasAgg(fig)
    fig.add_subplot().plot([0, 1], [1, 0])
    return fig


def test_repo_root_from_nested_dir(tmp_path, monkeypatch):
    (tmp_path / "pyproject.toml").write_text("[project]\nname = 'x'\n")
    nested = tmp_path / "a" / "b" / "c"
    nested.mkdir(parents=True)
    assert repo_root(nested) == tmp_path.resolve()
    monkeypatch.chdir(nested)
    assert repo_root() == tmp_path.resolve()


def test_repo_root_missing_raises(tmp_path):
    # tmp_path lives outside any repository, so no pyproject.toml is found above it
    if any((d / "pyproject.toml").is_file() for d in (tmp_path, *tmp_path.parents)):
        pytest.skip("a pyproject.toml lies above the temporary directory")
    with pytest.raises(FileNotFoundError, match="pyproject.toml"):
        repo_root(tmp_path)


def test_notebook_size(monkeypatch):
    monkeypatch.delenv(SIZE_ENV, raising=False)
    assert notebook_size() == "full"
    monkeypatch.setenv(SIZE_ENV, "small")
    assert notebook_size() == "small"
    monkeypatch.setenv(SIZE_ENV, "tiny")
    with pytest.raises(ValueRangeError, match=SIZE_ENV):
        notebook_size()


def test_show_saves_png_into_figdir(tmp_path, monkeypatch):
    figdir = tmp_path / "figs"
    monkeypatch.setenv(FIGDIR_ENV, str(figdir))
    fig = _figure()
    show(fig, "demo", prefix="02_")
    out = figdir / "02_demo.png"
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    show(fig)  # no name: nothing saved
    assert [p.name for p in figdir.iterdir()] == ["02_demo.png"]


def test_show_without_figdir_saves_nothing(tmp_path, monkeypatch):
    monkeypatch.delenv(FIGDIR_ENV, raising=False)
    monkeypatch.chdir(tmp_path)
    # outside an IPython shell nothing is displayed and the figure is returned
    fig = _figure()
    assert show(fig, "demo") is fig
    assert list(tmp_path.iterdir()) == []
