"""Benchmark of the speech input on audio_fixtures/, printed as tables.

    .venv/bin/python bench/voice_bench.py [--workers 2] [--limit N] [--family F ...]
        [--condition C ...] [--no-rtf] [--doubt-ratio R] [--rounder-doubt-ratio R]
        [--denoise-gain-floor G] [--dump FILE]

* one row per fixture family and condition (the manifest's `family` and `condition`; the base
  files are family "base", condition "clean" or "white N dB"):
  - whole command right: the command `teachbot hear` chooses equals the expected one (the
    wire-format dict without its `text` echo and `reply`; for not-understood input, that it is
    not understood) and no "did you mean" question is asked;
  - right or asked with it: whole command right, or a question whose options hold the expected
    command (the answer then settles it);
  - the grammar path alone (the unshifted grammar reading's best hypothesis -> parser) and the
    free path alone (free best hypothesis -> parser), for comparison;
  - spurious commands: a command understood from a negative or from non-speech (a fragment
    such as "max five meters" counts: it is an understood command, which would amend a step);
  - asked: the share of utterances heard with options (nlu/ranking.py's doubt, a "did you mean"
    question), and how many of those held the expected command among the options;
  - wrong numbers asked about: of the utterances whose chosen command is the expected one but
    for a number, a landmark or say/save (wrong if acted on), how many asked with the expected
    command among the options, and (in brackets) how many had the expected command in the
    grammar's N-best at all (nlu.ranking.support; the others cannot be asked about);
  - cut at a pause (pauses family): the utterance ended inside the silence the manifest's
    `pause_s` names, so the command's tail was not heard with it;
* real-time factor of the grammar recogniser, the free one and both (CPU seconds per second of
  audio fed, each recogniser on its own worker thread);
* latency from the end of speech to the parsed command, for the short kind (an utterance whose
  end was not held) and the held kind (`Utterance.held`: the words heard could go on, so the
  pause was waited out up to the long bound), on the base clean fixtures and the pauses family,
  each file heard again with 2 s of silence after it (a fixture's own 0.6 s tail would end the
  stream before the long bound): the VAD hangover (end of speech -> end decision) plus compute (end decision -> parsed command:
  the final decodes, the vote and the parse). The recognisers are fed while the utterance is
  spoken, so compute is what remains after the hangover; this holds on a live microphone as long
  as the real-time factor of both is below 1, which the table shows. Compute is measured again on
  one thread, so it is not shared with another decode;
* every file wrong only in a number: the expected command's support against the chosen one's
  and their roundness (nlu/ranking.py's doubt rule: why it was or was not asked about);
* the targets, PASS or FAIL each, judged on whole command right with a question counted as not
  right (the share right or settled by the question follows each, in brackets); and the two
  did-you-mean targets: asks rarely (at most ASK_RARELY_CLEAN of the clean utterances: base
  clean and the clean families), and most wrong numbers turned into a question (more than half
  of the files wrong only in a number whose expected command the readings hold, over every
  family of the run), with the share of all utterances asked about;
* the wall time and the CPU time of the run (all threads).
The base and noise families (649 files) take 521 CPU s (269 + 252, without the real-time-factor
table), reverb and unseen voices (132) 114 CPU s: the whole run fits in 15 min on 2 unshared
cores.
"""

from __future__ import annotations

import argparse
import itertools
import json
import statistics
import sys
import threading
import time
from collections import defaultdict
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from nlu.parser import Command, parse  # noqa: E402
from nlu import ranking  # noqa: E402
from nlu.hypotheses import Hypothesis  # noqa: E402
from nlu.ranking import _command_key, askable, roundness, support  # noqa: E402
from voice.chunks import CHUNK_S, CHUNK_SAMPLES  # noqa: E402
from voice.denoise import DenoiseConfig  # noqa: E402
from voice.recogniser import GRAMMAR_LEADS_MS  # noqa: E402
from voice.replay import file_chunks  # noqa: E402
from voice.transcriber import Heard, Transcriber  # noqa: E402

FIXTURES = ROOT / "audio_fixtures"
CLEAN_FAMILIES = ("pauses", "far", "reverb", "tempo")  # the ">= 98 %" target, each as a whole
CLEAN_TARGET, NOISE_TARGET, NOISE_TARGET_DB = 0.98, 0.95, 10
# "ask rarely" and "turn most wrong numbers into a question" are the words; the bounds
# are our choice: at most 2 % of the clean families' utterances asked about, and more than half
# of the wrong numbers that can be asked about (the expected command in the readings) asked.
ASK_RARELY_CLEAN = 0.02
SHORT_P50_TARGET_MS = 350
LATENCY_FILES = 30  # per latency group, heard again on one thread
TRAILING_SILENCE_S = 2.0  # silence after each file heard for latency (more than the long bound)
RTF_FILES = 20  # base clean files fed to each recogniser set for the real-time factor
FRONT_END = {"denoise": DenoiseConfig()}  # the transcribers' front end (--denoise-gain-floor)


def key(d: dict) -> dict:
    """A command's meaning: the wire format without the words it was said in."""
    d = dict(d)
    d.pop("text", None)
    d.pop("reply", None)
    return d if d.get("understood") else {"understood": False}


def percentile(values, q):
    values = sorted(values)
    return values[min(len(values) - 1, int(round(q * (len(values) - 1))))]


def family(e: dict) -> str:
    return e.get("family") or "base"


def condition(e: dict) -> str:
    if e.get("condition"):
        return e["condition"]
    return "clean" if e.get("snr_db") is None else f"white {e['snr_db']} dB"


@dataclass(frozen=True)
class Row:
    """One fixture heard: what was chosen, and how it compares with the manifest."""

    entry: dict
    heard: Heard
    right: bool  # whole command right, no question
    grammar_right: bool
    free_right: bool
    asked: bool
    right_among_options: bool
    spurious: bool
    wrong_number: bool  # the chosen command is the expected one but for a number or say/save
    in_n_best: bool  # the expected command is among the grammar readings' hypotheses
    cut: bool | None  # None: no pause in the file
    supports: tuple[float, float] = (0.0, 0.0)  # the chosen command's and the expected one's
    commands: tuple[tuple[dict, float], ...] = ()  # every command the readings hold, its support
    readings: tuple[list, ...] = ()  # every frame shift's grammar N-best (for --dump)

    @property
    def held(self) -> bool:
        return self.heard.utterance.held


def hypothesis_dict(h: Hypothesis) -> dict:
    """A hypothesis as JSON (`--dump`): its score and its words with their times."""
    return {"score": h.score, "words": [[w.word, w.start_s, w.end_s] for w in h.words]}


def spurious(command: Command, expected: dict) -> bool:
    """A command heard where none was said: anything understood on a negative or non-speech
    file, a fragment (kind "fragment") included."""
    return not expected["understood"] and (command.understood or
                                            command.to_dict().get("kind") == "fragment")


def hear_all(entries: list[dict], workers: int) -> list[Row]:
    local = threading.local()

    def hear(e: dict) -> Row:
        if not hasattr(local, "t"):
            local.t = Transcriber(**FRONT_END).open()
            finish = local.t.recogniser.finish

            def keep(*args, **kwargs):  # the unshifted reading, for the grammar-path column
                local.readings, free = finish(*args, **kwargs)
                return local.readings, free

            local.t.recogniser.finish = keep
        local.readings = []
        h = local.t.hear_file(FIXTURES / e["file"])
        expected = key(e["expected"])
        readings = local.readings
        unshifted = readings[0] if readings else []
        grammar = unshifted[0].known_text if unshifted else ""
        free = h.free[0].text if h.free else ""
        options = tuple(getattr(h, "options", ()))
        pause = e.get("pause_s")
        numbers = support(readings, h.free)[0]
        supports = (numbers.get(_command_key(h.command), (0.0, None))[0],
                    next((s for s, c in numbers.values() if key(c.to_dict()) == expected), 0.0))
        return Row(supports=supports, readings=tuple(readings),
                   commands=tuple((c.to_dict(), round(s, 5)) for s, c in numbers.values()),
                   entry=e, heard=h,
                   right=key(h.command.to_dict()) == expected and not options,
                   grammar_right=key(parse(grammar).to_dict()) == expected,
                   free_right=key(parse(free).to_dict()) == expected,
                   asked=bool(options),
                   right_among_options=any(key(o.to_dict()) == expected for o in options),
                   spurious=spurious(h.command, e["expected"]),
                   wrong_number=(key(h.command.to_dict()) != expected and
                                 e["expected"]["understood"] and
                                 askable(h.command, Command.from_dict(e["expected"]))),
                   in_n_best=any(key(c.to_dict()) == expected for _, c in numbers.values()),
                   cut=None if not pause else pause[0] <= h.utterance.end_s < pause[1])

    done = []

    def counted(e: dict) -> Row:
        row = hear(e)
        done.append(row)
        if len(done) % 50 == 0:
            print(f"  {len(done)} of {len(entries)} heard", file=sys.stderr, flush=True)
        return row

    with ThreadPoolExecutor(workers) as pool:
        return list(pool.map(counted, entries))


def rtf(entries, grammar: bool, free: bool) -> float:
    """CPU seconds per audio second for feeding + finishing (one thread)."""
    t = Transcriber(grammar=grammar, free=free, **FRONT_END).open()
    audio_s = cpu_s = 0.0
    for e in entries:
        chunks = list(file_chunks(FIXTURES / e["file"]))
        start = time.process_time()
        t.recogniser.reset()
        for c in chunks:
            t.recogniser.accept(c)
        t.recogniser.finish()
        cpu_s += time.process_time() - start
        audio_s += len(chunks) * CHUNK_S
    return cpu_s / audio_s


def share(part: int, n: int) -> str:
    return f"{part / n:.1%}" if n else "-"


def accuracy_table(groups: dict[tuple[str, str], list[Row]]) -> None:
    print("| family | condition | n | whole command right | right or asked with it | grammar path "
          "| free path "
          "| spurious commands | asked \"did you mean\" (right among options) "
          "| wrong numbers asked about (of those in the N-best) | cut at a pause |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for (fam, cond), rows in groups.items():
        n = len(rows)
        asked = [r for r in rows if r.asked]
        paused = [r for r in rows if r.cut is not None]
        cut = f"{sum(r.cut for r in paused)} of {len(paused)}" if paused else ""
        numbers = [r for r in rows if r.wrong_number]
        print(f"| {fam} | {cond} | {n} | {share(sum(r.right for r in rows), n)} "
              f"| {share(sum(r.right or r.right_among_options for r in rows), n)} "
              f"| {share(sum(r.grammar_right for r in rows), n)} "
              f"| {share(sum(r.free_right for r in rows), n)} | {sum(r.spurious for r in rows)} "
              f"| {share(len(asked), n)} ({sum(r.right_among_options for r in asked)} of "
              f"{len(asked)}) | {sum(r.right_among_options for r in numbers)} of {len(numbers)} "
              f"({sum(r.in_n_best for r in numbers)}) | {cut} |")


def latency_table(groups: dict[tuple[str, str], list[Row]]) -> dict[str, list[float]]:
    """Totals in ms by latency group ("base clean, short", ...), hearing again on one thread.

    Each file is heard again with TRAILING_SILENCE_S of silence after it: a fixture ends 0.6 s
    after its speech, before the long bound, so without it a held end would be the file's end."""
    candidates: dict[str, list[Row]] = defaultdict(list)
    for (fam, cond), rows in groups.items():
        if (fam, cond) == ("base", "clean") or fam == "pauses":
            where = "base clean" if fam == "base" else "pauses"
            candidates[where] += [r for r in rows if r.heard.utterance.heard_speech]
    t = Transcriber(**FRONT_END).open()
    heard: dict[str, list[Heard]] = defaultdict(list)
    silence = [np.zeros(CHUNK_SAMPLES, np.int16)] * round(TRAILING_SILENCE_S / CHUNK_S)
    for where, rows in candidates.items():
        for r in rows:
            groups_full = all(len(heard[f"{where}, {kind}"]) >= LATENCY_FILES
                              for kind in ("short", "held"))
            if groups_full:
                break
            again = t.hear_chunks(itertools.chain(file_chunks(r.heard.source), silence),
                                  source=r.heard.source)
            if again.utterance.reason != "silence":
                continue
            name = f"{where}, {'held' if again.utterance.held else 'short'}"
            if len(heard[name]) < LATENCY_FILES:
                heard[name].append(again)
    totals: dict[str, list[float]] = {}
    print("\n| end of speech -> parsed command (ms) | n | VAD hangover median / p95 "
          "| compute median / p95 | total median / p95 |")
    print("|---|---:|---:|---:|---:|")
    for name in ("base clean, short", "base clean, held", "pauses, short", "pauses, held"):
        hangover = [h.hangover_s * 1000 for h in heard[name]]
        compute = [h.compute_s * 1000 for h in heard[name]]
        total = totals[name] = [a + b for a, b in zip(compute, hangover)]
        if not total:
            print(f"| {name} | 0 | - | - | - |")
            continue
        print(f"| {name} | {len(total)} | {statistics.median(hangover):.0f} / "
              f"{percentile(hangover, 0.95):.0f} | {statistics.median(compute):.0f} / "
              f"{percentile(compute, 0.95):.0f} | {statistics.median(total):.0f} / "
              f"{percentile(total, 0.95):.0f} |")
    return totals


def wrong_numbers_table(groups: dict[tuple[str, str], list[Row]]) -> None:
    """Every file whose chosen command is wrong only in a number (or say/save): what was chosen,
    whether it was asked about, and why not: the expected command's support against the chosen
    one's (nlu.ranking.support; 0 when it is not in the readings) and both roundnesses."""
    print("\n| wrong number | condition | said | chosen | asked | expected's support / chosen's "
          "| roundness expected / chosen |")
    print("|---|---|---|---|---|---:|---:|")
    for (fam, cond), rows in groups.items():
        for r in rows:
            if not r.wrong_number:
                continue
            expected = Command.from_dict(r.entry["expected"])
            own, rival = r.supports
            ratio = f"{rival / own:.2f}" if own else "-"
            print(f"| {Path(r.entry['file']).name} | {fam} {cond} | {r.entry['transcript']} "
                  f"| {r.heard.transcript} | {'yes' if r.right_among_options else 'no'} "
                  f"| {ratio} | {roundness(expected)} / {roundness(r.heard.command)} |")


def verdict(name: str, rows: list[Row], target: float) -> str:
    """One target: whole command right, a question counted as not right, then (not judged) the
    share right or settled by the question's answer."""
    right = sum(r.right for r in rows) / len(rows)
    settled = sum(r.right or r.right_among_options for r in rows) / len(rows)
    return (f"{name} {right:.1%} (>= {target:.0%}) {'PASS' if right >= target else 'FAIL'} "
            f"[right or settled by the question {settled:.1%}]")


def targets(groups: dict[tuple[str, str], list[Row]], totals: dict[str, list[float]]) -> None:
    """The summary lines: PASS/FAIL for each target the data of this run covers."""
    verdicts = []
    for fam in CLEAN_FAMILIES:
        rows = [r for (f, _), rs in groups.items() if f == fam for r in rs]
        if rows:
            verdicts.append(verdict(fam, rows, CLEAN_TARGET))
    for (fam, cond), rows in groups.items():
        if fam in ("base", "noise") and cond.endswith(f" {NOISE_TARGET_DB} dB"):
            verdicts.append(verdict(cond, rows, NOISE_TARGET))
    paused = [r for (f, _), rs in groups.items() if f == "pauses" for r in rs]
    if paused:
        cut = sum(bool(r.cut) for r in paused)
        verdicts.append(f"cut at a pause {cut} (0) {'PASS' if cut == 0 else 'FAIL'}")
    clean = [r for (f, c), rs in groups.items()
             if f in CLEAN_FAMILIES or (f, c) == ("base", "clean") for r in rs]
    if clean:
        asked = sum(r.asked for r in clean)
        verdicts.append(f"asks rarely: {asked} of {len(clean)} clean utterances asked about "
                        f"({share(asked, len(clean))}, <= {ASK_RARELY_CLEAN:.0%}) "
                        f"{'PASS' if asked <= ASK_RARELY_CLEAN * len(clean) else 'FAIL'}")
    every = [r for rs in groups.values() for r in rs]
    askable_wrong = [r for r in every if r.wrong_number and r.in_n_best]
    if askable_wrong:
        turned = sum(r.right_among_options for r in askable_wrong)
        verdicts.append(f"most wrong numbers turned into a question: {turned} of "
                        f"{len(askable_wrong)} (> half) "
                        f"{'PASS' if 2 * turned > len(askable_wrong) else 'FAIL'} "
                        f"[asked about {sum(r.asked for r in every)} of {len(every)} utterances "
                        f"in all, {share(sum(r.asked for r in every), len(every))}]")
    short = totals.get("base clean, short", [])
    if short:
        p50 = statistics.median(short)
        verdicts.append(f"short-kind p50 {p50:.0f} ms (<= {SHORT_P50_TARGET_MS} ms) "
                        f"{'PASS' if p50 <= SHORT_P50_TARGET_MS else 'FAIL'}")
    print("\ntargets (whole command right; a \"did you mean\" question counts as not right):\n  "
          + "\n  ".join(verdicts))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--limit", type=int, default=None,
                        help="use only the first N entries per family and condition")
    parser.add_argument("--family", action="append", default=None,
                        help="only this family (repeat for more); default: all")
    parser.add_argument("--condition", action="append", default=None,
                        help='only this condition ("white 10 dB", "pink 5 dB"; repeat for more)')
    parser.add_argument("--no-rtf", action="store_true", help="skip the real-time-factor table")
    parser.add_argument("--dump", type=Path, default=None,
                        help="write each file's chosen, expected and supported commands as JSON "
                             "(to try other doubt rules on)")
    parser.add_argument("--doubt-ratio", type=float, default=None,
                        help=f"nlu.ranking.DOUBT_RATIO for this run (default "
                             f"{ranking.DOUBT_RATIO})")
    parser.add_argument("--rounder-doubt-ratio", type=float, default=None,
                        help=f"nlu.ranking.ROUNDER_DOUBT_RATIO for this run (default "
                             f"{ranking.ROUNDER_DOUBT_RATIO})")
    parser.add_argument("--denoise-gain-floor", type=float, default=None, metavar="G",
                        help=f"voice.denoise.DenoiseConfig.gain_floor (amplitude) for this run "
                             f"(default {DenoiseConfig().gain_floor}; 1: no suppression)")
    args = parser.parse_args()
    if args.denoise_gain_floor is not None:
        FRONT_END["denoise"] = DenoiseConfig(gain_floor=args.denoise_gain_floor)
    if args.doubt_ratio is not None:
        ranking.DOUBT_RATIO = args.doubt_ratio
    if args.rounder_doubt_ratio is not None:
        ranking.ROUNDER_DOUBT_RATIO = args.rounder_doubt_ratio
    files = json.loads((FIXTURES / "manifest.json").read_text())["files"]
    groups_e: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for e in files:
        if (args.family is None or family(e) in args.family) and \
                (args.condition is None or condition(e) in args.condition):
            groups_e[(family(e), condition(e))].append(e)
    if args.limit:
        groups_e = {g: es[: args.limit] for g, es in groups_e.items()}
    entries = [e for es in groups_e.values() for e in es]
    print(f"teachbot voice benchmark: {len(entries)} fixture files, {args.workers} worker "
          f"threads, DOUBT_RATIO {ranking.DOUBT_RATIO}, ROUNDER_DOUBT_RATIO "
          f"{ranking.ROUNDER_DOUBT_RATIO}, denoise gain floor "
          f"{FRONT_END['denoise'].gain_floor}\n")
    started, started_cpu = time.perf_counter(), time.process_time()
    heard = {id(r.entry): r for r in hear_all(entries, args.workers)}
    groups = {g: [heard[id(e)] for e in es] for g, es in groups_e.items()}
    accuracy_table(groups)
    wrong_numbers_table(groups)
    if args.dump is not None:
        args.dump.write_text(json.dumps([
            {"file": r.entry["file"], "family": f, "condition": c, "expected": r.entry["expected"],
             "chosen": r.heard.command.to_dict(),
             "options": [o.to_dict() for o in r.heard.options], "right": r.right,
             "commands": r.commands,
             "readings": [[hypothesis_dict(h) for h in g] for g in r.readings],
             "free": [hypothesis_dict(h) for h in r.heard.free]}
            for (f, c), rows in groups.items() for r in rows]))
    if not args.no_rtf:
        sample = groups_e.get(("base", "clean"), entries)[:RTF_FILES]
        rtf_g, rtf_f, rtf_b = (rtf(sample, True, False), rtf(sample, False, True),
                               rtf(sample, True, True))
        print("\n| real-time factor (CPU s per audio s; each recogniser on its own thread) "
              "| value |")
        print("|---|---:|")
        print(f"| grammar recogniser ({len(GRAMMAR_LEADS_MS)} frame shifts) | {rtf_g:.3f} |")
        print(f"| free recogniser | {rtf_f:.3f} |")
        print(f"| both (as used) | {rtf_b:.3f} |")
        print(f"| free / one grammar reading cost ratio | "
              f"{rtf_f / (rtf_g / len(GRAMMAR_LEADS_MS)):.1f}x |")
    totals = latency_table(groups)
    targets(groups, totals)
    print(f"\n({time.perf_counter() - started:.0f} s wall, "
          f"{time.process_time() - started_cpu:.0f} CPU s in all threads)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
