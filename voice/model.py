"""Finding, fetching and loading the offline Vosk model that stands in for the paper's Google
Speech API (§4).

The model is `vosk-model-small-en-us-0.15`. It is looked for in this order:

1. an explicit path (`--model PATH`);
2. the environment variable `VOSK_MODEL_PATH` (the model folder itself, or a folder holding it,
   which is how vosk itself reads the variable);
3. the project cache, `${XDG_CACHE_HOME:-~/.cache}/teachbot/vosk-model-small-en-us-0.15`;
4. vosk's own model folders (`/usr/share/vosk`, `~/.cache/vosk`, ...);
5. the Maven artifact `com.alphacephei:vosk-model-en:0.3.45` (an Android .aar, i.e. a zip whose
   folder `assets/model-en-us/` is this model), taken from the local Maven repository or fetched
   with `mvn dependency:get`, and unpacked into the project cache;
6. vosk's own download by name (needs internet).

If none works, `ModelNotFoundError` lists what was tried and how to fix it.
`teachbot model fetch` runs steps 1-6 once and does nothing on a second run.
"""

from __future__ import annotations

import functools
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path

from api.errors import ModelNotFoundError

MODEL_NAME = "vosk-model-small-en-us-0.15"
MAVEN_GROUP = "com.alphacephei"
MAVEN_ARTIFACT = "vosk-model-en"
MAVEN_VERSION = "0.3.45"
MAVEN_COORDINATES = f"{MAVEN_GROUP}:{MAVEN_ARTIFACT}:{MAVEN_VERSION}:aar"
AAR_MODEL_FOLDER = "assets/model-en-us/"

# Files without which Vosk cannot load the model or cannot run a grammar recogniser.
REQUIRED_FILES = ("am/final.mdl", "conf/mfcc.conf", "conf/model.conf",
                  "graph/phones/word_boundary.int")
# A grammar (`KaldiRecognizer(model, rate, grammar)`) needs the lookahead graph HCLr + Gr;
# a model with a static HCLG.fst only decodes free speech.
LOOKAHEAD_GRAPH = ("graph/HCLr.fst", "graph/Gr.fst")
STATIC_GRAPH = ("graph/HCLG.fst",)


@dataclass(frozen=True)
class Attempt:
    """One place the lookup looked, and what it found there."""

    place: str
    outcome: str

    def __str__(self) -> str:
        return f"{self.place}: {self.outcome}"


def project_cache_dir() -> Path:
    """The project cache folder for models: `${XDG_CACHE_HOME:-~/.cache}/teachbot`."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "teachbot"


def project_model_dir() -> Path:
    return project_cache_dir() / MODEL_NAME


def vosk_model_dirs() -> list[Path]:
    """vosk's own model folders (the list in `vosk.MODEL_DIRS`, without the env variable)."""
    return [Path("/usr/share/vosk"), Path.home() / "AppData/Local/vosk", Path.home() / ".cache/vosk"]


def maven_repository() -> Path:
    """The local Maven repository (`-Dmaven.repo.local` via MAVEN_OPTS is honoured)."""
    for option in os.environ.get("MAVEN_OPTS", "").split():
        if option.startswith("-Dmaven.repo.local="):
            return Path(option.split("=", 1)[1]).expanduser()
    return Path.home() / ".m2" / "repository"


def maven_aar_path() -> Path:
    return (maven_repository() / MAVEN_GROUP.replace(".", "/") / MAVEN_ARTIFACT / MAVEN_VERSION
            / f"{MAVEN_ARTIFACT}-{MAVEN_VERSION}.aar")


def check_model_dir(path: Path) -> str | None:
    """None when `path` holds a complete model, else what is wrong with it."""
    if not path.is_dir():
        return "does not exist" if not path.exists() else "is not a folder"
    missing = [name for name in REQUIRED_FILES if not (path / name).is_file()]
    if not all((path / name).is_file() for name in LOOKAHEAD_GRAPH) and \
            not all((path / name).is_file() for name in STATIC_GRAPH):
        missing.append("graph/HCLr.fst + graph/Gr.fst (or graph/HCLG.fst)")
    if missing:
        return "not a complete Vosk model, missing " + ", ".join(missing)
    return None


def supports_grammar(path: Path) -> bool:
    """Whether the model has the lookahead graph a grammar recogniser needs."""
    return all((path / name).is_file() for name in LOOKAHEAD_GRAPH)


class Progress:
    """Byte progress on stderr: one rewritten line on a terminal, every 10 % otherwise."""

    def __init__(self, label: str, total: int, quiet: bool = False) -> None:
        self.label, self.total, self.quiet = label, max(total, 1), quiet
        self.done = 0
        self.last_decile = -1
        self.tty = sys.stderr.isatty()

    def advance(self, n: int) -> None:
        self.done += n
        if self.quiet:
            return
        percent = 100 * self.done // self.total
        text = f"{self.label}: {percent:3d}% ({self.done / 1e6:.1f} / {self.total / 1e6:.1f} MB)"
        if self.tty:
            print("\r" + text, end="", file=sys.stderr, flush=True)
        elif percent // 10 != self.last_decile:
            self.last_decile = percent // 10
            print(text, file=sys.stderr, flush=True)

    def finish(self) -> None:
        if self.tty and not self.quiet:
            print(file=sys.stderr, flush=True)


def unpack_aar(aar: Path, target: Path, quiet: bool = False) -> Path:
    """Unpack the model folder of the Maven .aar into `target`, checked, atomically (a temporary
    folder beside it, renamed when complete), so an interrupted run leaves no half model."""
    try:
        archive = zipfile.ZipFile(aar)
    except (OSError, zipfile.BadZipFile) as error:
        raise ModelNotFoundError(f"{aar} is not a readable zip (.aar) file: {error}") from error
    with archive:
        members = [info for info in archive.infolist()
                   if info.filename.startswith(AAR_MODEL_FOLDER) and not info.is_dir()]
        if not members:
            raise ModelNotFoundError(f"{aar} has no folder {AAR_MODEL_FOLDER}")
        target.parent.mkdir(parents=True, exist_ok=True)
        temp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
        try:
            progress = Progress(f"unpacking {MODEL_NAME}", sum(m.file_size for m in members), quiet)
            for info in members:
                relative = info.filename[len(AAR_MODEL_FOLDER):]
                out = temp / relative
                if ".." in Path(relative).parts:
                    raise ModelNotFoundError(f"{aar}: unsafe path {info.filename!r} in archive")
                out.parent.mkdir(parents=True, exist_ok=True)
                # ZipFile checks each member's CRC-32 as it is read.
                with archive.open(info) as src, open(out, "wb") as dst:
                    while block := src.read(1 << 20):
                        dst.write(block)
                        progress.advance(len(block))
                if out.stat().st_size != info.file_size:
                    raise ModelNotFoundError(f"{aar}: {info.filename} unpacked to the wrong size")
            progress.finish()
            problem = check_model_dir(temp)
            if problem:
                raise ModelNotFoundError(f"the model unpacked from {aar} is {problem}")
            if target.exists():
                shutil.rmtree(target)
            temp.rename(target)
        except BaseException:
            shutil.rmtree(temp, ignore_errors=True)
            raise
    return target


def fetch_with_maven(quiet: bool = False) -> tuple[Path | None, str]:
    """Get the .aar from the local Maven repository, running `mvn dependency:get` if needed."""
    aar = maven_aar_path()
    if not aar.is_file():
        mvn = shutil.which("mvn")
        if mvn is None:
            return None, f"{aar} absent and `mvn` is not installed"
        if not quiet:
            print(f"fetching {MAVEN_COORDINATES} with mvn ...", file=sys.stderr, flush=True)
        try:
            run = subprocess.run([mvn, "-q", "dependency:get", f"-Dartifact={MAVEN_COORDINATES}",
                                  "-Dtransitive=false"], capture_output=True, text=True, timeout=1800)
        except (OSError, subprocess.TimeoutExpired) as error:
            return None, f"`mvn dependency:get` failed: {error}"
        if run.returncode != 0 or not aar.is_file():
            tail = (run.stdout + run.stderr).strip().splitlines()[-3:]
            return None, f"`mvn dependency:get` failed (exit {run.returncode}): {' | '.join(tail)}"
    return unpack_aar(aar, project_model_dir(), quiet), f"unpacked from {aar}"


def fetch_with_vosk() -> tuple[Path | None, str]:
    """vosk's own download by name (internet) into `~/.cache/vosk`."""
    try:
        import vosk
        vosk.SetLogLevel(-1)
        vosk.Model(model_name=MODEL_NAME)  # downloads into vosk's cache when it is not there
    except (Exception, SystemExit) as error:  # vosk calls sys.exit(1) on an unknown name
        return None, f"vosk's download failed: {type(error).__name__}: {error}"
    for folder in vosk_model_dirs():
        if check_model_dir(folder / MODEL_NAME) is None:
            return folder / MODEL_NAME, "downloaded by vosk"
    return None, "vosk reported success but no model folder was found"


def find_model(explicit: str | os.PathLike | None = None, fetch: bool = True,
               quiet: bool = False) -> Path:
    """The model folder, by the lookup order of this module's docstring.

    An explicit path that is not a model is an error at once (the user asked for it). With
    `fetch=False` steps 5 and 6 are skipped.
    """
    tried: list[Attempt] = []
    if explicit is not None:
        path = Path(explicit).expanduser()
        problem = check_model_dir(path)
        if problem is None:
            return path
        raise ModelNotFoundError(f"--model {path}: {problem}")
    env = os.environ.get("VOSK_MODEL_PATH")
    if env:
        for path in (Path(env).expanduser(), Path(env).expanduser() / MODEL_NAME):
            problem = check_model_dir(path)
            if problem is None:
                return path
            tried.append(Attempt(f"VOSK_MODEL_PATH {path}", problem))
    candidates = [("project cache", project_model_dir())]
    candidates += [("vosk cache", folder / MODEL_NAME) for folder in vosk_model_dirs()]
    for label, path in candidates:
        problem = check_model_dir(path)
        if problem is None:
            return path
        tried.append(Attempt(f"{label} {path}", problem))
    if fetch:
        for label, fetcher in (("maven", lambda: fetch_with_maven(quiet)), ("vosk download", fetch_with_vosk)):
            try:
                path, outcome = fetcher()
            except ModelNotFoundError as error:
                path, outcome = None, str(error)
            if path is not None:
                return path
            tried.append(Attempt(label, outcome))
    lines = "\n  ".join(str(t) for t in tried)
    raise ModelNotFoundError(
        f"no Vosk model {MODEL_NAME} found. Tried:\n  {lines}\n"
        f"Fix: run `teachbot model fetch` on a machine with Maven or internet, or unpack "
        f"{MODEL_NAME}.zip (https://alphacephei.com/vosk/models) and pass --model DIR or set "
        f"VOSK_MODEL_PATH=DIR.")


@functools.lru_cache(maxsize=4)
def _load(path: str):
    import vosk
    vosk.SetLogLevel(-1)
    try:
        return vosk.Model(path)
    except Exception as error:  # vosk raises a bare Exception("Failed to create a model")
        raise ModelNotFoundError(f"Vosk could not load the model in {path}: {error}") from error


def load_model(explicit: str | os.PathLike | None = None):
    """The loaded `vosk.Model` (loaded once per process and folder; loading takes ~1 s)."""
    return _load(str(find_model(explicit)))


# -- derived model folders -------------------------------------------------------------------

MFCC_CONF = "conf/mfcc.conf"
KALDI_DEFAULT_DITHER = 1.0  # Kaldi's --dither when a model's mfcc.conf does not set it


def overlay_model_dir(model_path: str | os.PathLike, tag: str, files: dict[str, bytes],
                      hide: frozenset[str] = frozenset(), cache: Path | None = None) -> Path:
    """A model folder beside `model_path` that is the same model except for `files` (relative
    path -> contents, written) and `hide` (relative paths left out): every other entry is a
    symbolic link into the real model, so it costs a few kilobytes. Built once (the folder name
    hashes the model path and the contents) and atomically; when the cache is not writable it is
    built for this process in a temporary folder."""
    model_path = Path(model_path).resolve()
    digest = hashlib.sha256(str(model_path).encode() + b"".join(
        name.encode() + b"\0" + data + b"\0" for name, data in sorted(files.items())) +
        "\0".join(sorted(hide)).encode()).hexdigest()[:16]
    name = f"{model_path.name}-{tag}-{digest}"
    root = (cache or project_cache_dir()) / name
    if root.is_dir():
        return root
    try:
        _write_overlay(root, model_path, files, hide)
    except OSError:  # a read-only cache
        import atexit

        folder = _process_temp_folder(f"teachbot-{tag}-")
        atexit.register(shutil.rmtree, folder, True)
        root = folder / name
        _write_overlay(root, model_path, files, hide)
    return root


def _process_temp_folder(prefix: str) -> Path:
    """A new temporary folder `<prefix><pid>-...`, after removing those of `prefix` whose process
    has ended: atexit does not run in a killed process, so the next one clears its folder."""
    for old in Path(tempfile.gettempdir()).glob(f"{prefix}*"):
        pid = old.name[len(prefix):].partition("-")[0]
        if pid.isdigit() and not _running(int(pid)):
            shutil.rmtree(old, ignore_errors=True)
    return Path(tempfile.mkdtemp(prefix=f"{prefix}{os.getpid()}-"))


def _running(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True  # another user's process (or a name that only looks like a pid): left alone
    return True


def _write_overlay(root: Path, model_path: Path, files: dict[str, bytes], hide: frozenset[str]) -> None:
    # the folders on the way to a written or hidden file are real folders; the rest are links
    folders = {str(Path(rel).parents[i]) for rel in set(files) | hide
               for i in range(len(Path(rel).parents) - 1)}

    def mirror(source: Path, target: Path, rel: str) -> None:
        for entry in source.iterdir():
            path = f"{rel}{entry.name}"
            if path in files or path in hide:
                continue
            if path in folders:
                (target / entry.name).mkdir()
                mirror(entry, target / entry.name, path + "/")
            else:
                (target / entry.name).symlink_to(entry)

    root.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=root.name + ".", dir=root.parent))
    try:
        mirror(model_path, tmp, "")
        for rel, data in files.items():
            (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
            (tmp / rel).write_bytes(data)
        try:
            tmp.rename(root)  # atomic: another process may have built the same folder
        except OSError:
            shutil.rmtree(tmp, ignore_errors=True)
            if not root.is_dir():
                raise
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


MODEL_CONF = "conf/model.conf"
# Kaldi's endpoint rules (--endpoint.rule1..5), moved out of reach: our endpointer decides where an
# utterance ends (voice/endpointer.py). With the model's own rules (0.5-1 s of trailing silence)
# Vosk cut an utterance at a pause inside a command ("turn to your right ... sixty degrees") and
# the grammar decoder began the rest again from the grammar's start, where "sixty degrees" is no
# command.
NO_ENDPOINT_S = 1000.0
NO_ENDPOINT_RULES = "".join(f"--endpoint.rule{i}.min-trailing-silence={NO_ENDPOINT_S:g}\n"
                            for i in range(1, 6)) + \
    f"--endpoint.rule5.min-utterance-length={NO_ENDPOINT_S:g}\n"


def decoding_overrides(model_path: str | os.PathLike) -> tuple[dict[str, bytes], float]:
    """The files our decoders change in a model, and the dither they add themselves.

    Kaldi dithers every frame (adds Gaussian noise of `--dither` standard deviation, in sample
    units, so that digital silence has a finite log energy), drawing from one process-wide random
    generator that every recogniser thread shares. So the same audio decoded twice gave different
    scores (by 1-3, enough to flip a near tie). We switch Kaldi's dither off and add the same
    noise ourselves from a generator restarted at each utterance (`VoskDecoder`): one file, one
    answer. And Vosk's own endpointing is switched off (NO_ENDPOINT_RULES). Returns
    ({"conf/mfcc.conf": text with --dither=0 appended, "conf/model.conf": with the endpoint rules
    appended}, the model's dither); a file the model lacks is not written."""
    files: dict[str, bytes] = {}
    dither = 0.0
    conf = Path(model_path) / MFCC_CONF
    if conf.is_file():
        text = conf.read_text()
        dither = KALDI_DEFAULT_DITHER
        for line in text.splitlines():
            if line.strip().startswith("--dither="):
                dither = float(line.strip().split("=", 1)[1])  # the last one counts, as in Kaldi
        if dither != 0.0:
            files[MFCC_CONF] = (text.rstrip("\n") + "\n--dither=0\n").encode()
    model_conf = Path(model_path) / MODEL_CONF
    if model_conf.is_file():  # the last setting of an option counts, as for the dither
        files[MODEL_CONF] = (model_conf.read_text().rstrip("\n") + "\n" + NO_ENDPOINT_RULES).encode()
    return files, dither


def decoding_model_dir(model_path: str | os.PathLike, cache: Path | None = None) -> tuple[Path, float]:
    """The model folder the free recogniser loads (the model with Kaldi's dither and Vosk's
    endpointing off, see `decoding_overrides`) and the dither the decoder adds itself."""
    files, dither = decoding_overrides(model_path)
    if not files:
        return Path(model_path), dither
    return overlay_model_dir(model_path, "decode", files, cache=cache), dither
