"""Where glaam looks for candide3.wfm: --candide, $GLAAM_CANDIDE, the repo's
assets/, the shared folder beside the repo; and what it says when nothing is
there."""

from __future__ import annotations

from pathlib import Path

import pytest

from glaam.candide.locate import ENV_VAR, candidate_paths, find_model_file, load_default_model
from glaam.candide.model import DEFAULT_ACTION_UNITS, CandideModel
from glaam.errors import GlaamError, ModelNotFoundError
from glaam.io.paths import user_dir

try:
    from tests._data import CANDIDE_PATH, candide_path
except ImportError:  # tests/ is on sys.path itself (no tests/__init__.py)
    from _data import CANDIDE_PATH, candide_path

TINY = "3\n0 0 0\n1 0 0\n0 1 0\n1\n0 1 2\n0\n0\n0\n0\n0\n0 0 0\n1 1 1\n0 0 0\n"


@pytest.fixture
def fake_repo(tmp_path, monkeypatch):
    """An empty user data folder ($GLAAM_HOME) with an empty shared data folder
    ($GLAAM_SHARED) beside it; no $GLAAM_CANDIDE."""
    home = tmp_path / "work" / "home"
    home.mkdir(parents=True)
    (tmp_path / "work" / "shared" / "assets").mkdir(parents=True)
    monkeypatch.setenv("GLAAM_HOME", str(home))
    monkeypatch.setenv("GLAAM_SHARED", str(tmp_path / "work" / "shared"))
    monkeypatch.delenv(ENV_VAR, raising=False)
    return home


def _wfm(path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(TINY)
    return path


def test_shared_folder_of_the_checkout(monkeypatch):
    from glaam.io import paths

    monkeypatch.delenv("GLAAM_SHARED", raising=False)
    assert paths.CHECKOUT_DIR is not None and (paths.CHECKOUT_DIR / "glaam" / "candide" / "locate.py").is_file()
    if CANDIDE_PATH.is_file():
        assert (paths.shared_dir() / "assets" / "candide3.wfm").resolve() == CANDIDE_PATH.resolve()


def test_error_types():
    assert issubclass(ModelNotFoundError, GlaamError)


def test_explicit_path_missing(tmp_path, monkeypatch):
    monkeypatch.delenv(ENV_VAR, raising=False)
    missing = tmp_path / "nope.wfm"
    with pytest.raises(ModelNotFoundError, match="nope.wfm"):
        find_model_file(missing)
    with pytest.raises(ModelNotFoundError):
        find_model_file(str(missing))
    with pytest.raises(ModelNotFoundError):
        find_model_file(tmp_path)  # a directory is not a model file


def test_explicit_path_missing_even_when_others_exist(fake_repo, tmp_path, monkeypatch):
    _wfm(fake_repo / "candide3.wfm")
    monkeypatch.setenv(ENV_VAR, str(_wfm(tmp_path / "env.wfm")))
    with pytest.raises(ModelNotFoundError):
        find_model_file(tmp_path / "typo.wfm")


def test_explicit_path_wins(fake_repo, tmp_path, monkeypatch):
    explicit = _wfm(tmp_path / "mine.wfm")
    monkeypatch.setenv(ENV_VAR, str(_wfm(tmp_path / "env.wfm")))
    _wfm(fake_repo / "candide3.wfm")
    assert find_model_file(explicit) == explicit
    assert find_model_file(str(explicit)) == explicit


def test_env_var_used(fake_repo, tmp_path, monkeypatch):
    env = _wfm(tmp_path / "from_env.wfm")
    monkeypatch.setenv(ENV_VAR, str(env))
    _wfm(fake_repo / "candide3.wfm")  # the env var comes first
    assert find_model_file() == env
    assert find_model_file(None) == env


def test_user_folder_then_shared(fake_repo):
    shared = _wfm(fake_repo.parent / "shared" / "assets" / "candide3.wfm")
    assert find_model_file() == shared
    local = _wfm(fake_repo / "candide3.wfm")
    assert find_model_file() == local


def test_candidate_order(fake_repo, tmp_path, monkeypatch):
    monkeypatch.setenv(ENV_VAR, str(tmp_path / "env.wfm"))
    assert candidate_paths(tmp_path / "x.wfm") == [
        tmp_path / "x.wfm",
        tmp_path / "env.wfm",
        fake_repo / "candide3.wfm",
        fake_repo.parent / "shared" / "assets" / "candide3.wfm",
    ]
    monkeypatch.delenv(ENV_VAR)
    assert candidate_paths() == [
        fake_repo / "candide3.wfm",
        fake_repo.parent / "shared" / "assets" / "candide3.wfm",
    ]


def test_nothing_found(fake_repo, tmp_path, monkeypatch):
    with pytest.raises(ModelNotFoundError) as info:
        find_model_file()
    msg = str(info.value)
    assert "Linköping" in msg and "--candide" in msg
    assert "GLAAM_CANDIDE" in msg and "candide3.wfm" in msg
    assert str(fake_repo / "candide3.wfm") in msg  # says where it looked
    # an env var pointing nowhere is listed among the places tried
    monkeypatch.setenv(ENV_VAR, str(tmp_path / "gone.wfm"))
    with pytest.raises(ModelNotFoundError) as info:
        find_model_file()
    assert str(tmp_path / "gone.wfm") in str(info.value)
    assert "Linköping" in str(info.value)


def test_load_default_model_explicit():
    m = load_default_model(candide_path())
    assert isinstance(m, CandideModel)
    assert m.action_unit_keys == DEFAULT_ACTION_UNITS
    m2 = load_default_model(candide_path(), ["jaw_drop"])
    assert m2.action_unit_keys == ("jaw_drop",)


def test_default_search_finds_the_shared_file(monkeypatch):
    candide_path()
    monkeypatch.delenv(ENV_VAR, raising=False)
    found = find_model_file()
    assert found.name == "candide3.wfm" and found.is_file()
    if not (user_dir() / "candide3.wfm").is_file():
        assert found.resolve() == CANDIDE_PATH.resolve()
