"""Finding and setting up the Vosk model: lookup order, the Maven .aar unpacking, clear errors."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from cli.main import main as teachbot
from voice import model
from api.errors import ModelNotFoundError
from voice_fixtures import REPO

REQUIRED = ("am/final.mdl", "conf/mfcc.conf", "conf/model.conf", "graph/phones/word_boundary.int",
            "graph/HCLr.fst", "graph/Gr.fst")


def fake_model(path: Path) -> Path:
    for name in REQUIRED:
        (path / name).parent.mkdir(parents=True, exist_ok=True)
        (path / name).write_bytes(b"x" * 10)
    return path


@pytest.fixture
def isolated(tmp_path, monkeypatch):
    """HOME, XDG_CACHE_HOME and the Maven repository in tmp; no VOSK_MODEL_PATH; no mvn."""
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    monkeypatch.delenv("VOSK_MODEL_PATH", raising=False)
    monkeypatch.setenv("MAVEN_OPTS", f"-Dmaven.repo.local={tmp_path / 'm2'}")
    monkeypatch.setattr(model, "vosk_model_dirs", lambda: [tmp_path / "home" / ".cache/vosk"])
    monkeypatch.setattr(model.shutil, "which", lambda name: None)
    monkeypatch.setattr(model, "fetch_with_vosk", lambda: (None, "no internet (test)"))
    return tmp_path


def test_explicit_path_wins_and_a_wrong_one_is_an_error(isolated):
    mine = fake_model(isolated / "mine")
    fake_model(isolated / "cache" / "teachbot" / model.MODEL_NAME)
    assert model.find_model(mine) == mine
    (isolated / "empty").mkdir()
    with pytest.raises(ModelNotFoundError, match="--model .*empty: not a complete Vosk model, missing am/final.mdl"):
        model.find_model(isolated / "empty")
    with pytest.raises(ModelNotFoundError, match="does not exist"):
        model.find_model(isolated / "absent")


def test_lookup_order_env_then_project_cache_then_vosk_cache(isolated, monkeypatch):
    vosk_cache = fake_model(isolated / "home" / ".cache/vosk" / model.MODEL_NAME)
    assert model.find_model() == vosk_cache
    project = fake_model(isolated / "cache" / "teachbot" / model.MODEL_NAME)
    assert model.find_model() == project
    env_parent = isolated / "models"
    env_model = fake_model(env_parent / model.MODEL_NAME)
    monkeypatch.setenv("VOSK_MODEL_PATH", str(env_parent))  # vosk's meaning: a folder of models
    assert model.find_model() == env_model
    monkeypatch.setenv("VOSK_MODEL_PATH", str(env_model))  # or the model folder itself
    assert model.find_model() == env_model


def test_nothing_found_lists_every_place_tried(isolated, monkeypatch):
    monkeypatch.setenv("VOSK_MODEL_PATH", str(isolated / "wrong"))
    with pytest.raises(ModelNotFoundError) as error:
        model.find_model()
    text = str(error.value)
    for expected in ("VOSK_MODEL_PATH", "project cache", "vosk cache", "maven", "`mvn` is not installed",
                     "vosk download", "no internet", "`teachbot model fetch`", "--model"):
        assert expected in text


def make_aar(path: Path, broken: bool = False) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("AndroidManifest.xml", "<manifest/>")
        for name in REQUIRED:
            if broken and name == "am/final.mdl":
                continue
            z.writestr(model.AAR_MODEL_FOLDER + name, b"model bytes " * 100)
    return path


def test_maven_aar_is_unpacked_checked_and_reused(isolated, capsys):
    make_aar(model.maven_aar_path())
    found = model.find_model()
    assert found == isolated / "cache" / "teachbot" / model.MODEL_NAME
    assert model.check_model_dir(found) is None
    assert "unpacking" in capsys.readouterr().err  # progress shown
    stamp = (found / "am/final.mdl").stat().st_mtime_ns
    teachbot(["model", "fetch"])  # second run: nothing to do
    assert (found / "am/final.mdl").stat().st_mtime_ns == stamp
    assert "unpacking" not in capsys.readouterr().err


def test_a_broken_aar_leaves_no_half_model(isolated):
    make_aar(model.maven_aar_path(), broken=True)
    with pytest.raises(ModelNotFoundError, match="missing am/final.mdl"):
        model.find_model()
    cache = isolated / "cache" / "teachbot"
    assert not (cache / model.MODEL_NAME).exists()
    assert [p for p in cache.iterdir()] == []  # the temporary folder was removed


def test_where_never_fetches(isolated, capsys):
    make_aar(model.maven_aar_path())
    assert teachbot(["model", "where"]) == 2
    assert "no Vosk model" in capsys.readouterr().err
    assert not (isolated / "cache" / "teachbot" / model.MODEL_NAME).exists()


def test_fetch_on_this_machine_is_idempotent_and_gives_a_loadable_model():
    # The real set-up step the Makefile runs (the model is already in the cache: quick).
    run = subprocess.run([sys.executable, "-m", "cli", "model", "fetch"], cwd=REPO,
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    assert "Vosk model ready" in run.stderr and "with grammar support" in run.stderr
    where = subprocess.run([sys.executable, "-m", "cli", "model", "where"], cwd=REPO,
                           capture_output=True, text=True, timeout=60)
    path = Path(where.stdout.strip())
    assert model.check_model_dir(path) is None and model.supports_grammar(path)
    assert model.load_model(path) is model.load_model(path)  # loaded once per process


def test_a_read_only_cache_builds_in_a_temp_folder_and_clears_those_of_killed_processes(
        tmp_path, monkeypatch):
    import os
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    dead = tmp_path / "tmp" / "teachbot-grammar-999999999-abc"  # no such pid: killed before atexit
    alive = tmp_path / "tmp" / f"teachbot-grammar-{os.getppid()}-def"  # our parent: still running
    other = tmp_path / "tmp" / "teachbot-decode-999999999-ghi"  # another tag: not ours to clear
    for folder in (dead, alive, other):
        (folder / "model").mkdir(parents=True)
    cache = tmp_path / "not-a-folder"
    cache.write_text("a file where the cache should be: nothing can be written under it")
    source = fake_model(tmp_path / "model")
    root = model.overlay_model_dir(source, "grammar", {"graph/Gr.fst": b"G"}, cache=cache)
    assert root.parent.name.startswith(f"teachbot-grammar-{os.getpid()}-")
    assert (root / "graph/Gr.fst").read_bytes() == b"G"
    assert (root / "am/final.mdl").read_bytes() == b"x" * 10  # linked into the real model
    assert not dead.exists() and alive.is_dir() and other.is_dir()
