"""Benchmark of the speech input on audio_fixtures/, printed as a table.

    .venv/bin/python bench/voice_bench.py [--workers 2] [--limit N]

* command accuracy (whole command right: the wire-format dict without its `text` echo; for
  not-understood input, that it is not understood) on the clean fixtures and at 20/10/5 dB SNR,
  for the grammar path alone (the unshifted grammar reading's best hypothesis -> parser), the
  free path alone (free best hypothesis -> parser), the combination with the grammar's
  unshifted reading only, and the combination `teachbot hear` uses (three frame shifts voting);
* real-time factor of the grammar recogniser, the free one and both (CPU seconds per second of
  audio fed, each recogniser on its own worker thread);
* latency from the end of speech to the parsed command: the VAD hangover (end of speech -> end
  decision, set by --hangover-ms) plus compute (end decision -> parsed command: the four final
  decodes, the vote and the parse). The recognisers are fed while the utterance is spoken, so
  compute is what remains after the hangover; this holds on a live microphone as long as the
  real-time factor of both is below 1, which the table shows.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from nlu.parser import parse  # noqa: E402
from voice.chunks import CHUNK_S  # noqa: E402
from voice.replay import file_chunks  # noqa: E402
from voice.recogniser import GRAMMAR_LEADS_MS  # noqa: E402
from voice.transcriber import Transcriber  # noqa: E402

FIXTURES = ROOT / "audio_fixtures"


def key(d: dict) -> dict:
    d = dict(d)
    d.pop("text", None)
    return d if d.get("understood") else {"understood": False}


def percentile(values, q):
    values = sorted(values)
    return values[min(len(values) - 1, int(round(q * (len(values) - 1))))]


def accuracy_table(entries, workers):
    local = threading.local()

    def hear(e):
        if not hasattr(local, "t"):
            local.t = Transcriber().open()
            local.one = Transcriber(leads_ms=(0,)).open()  # the grammar's unshifted reading only
        h = local.t.hear_file(FIXTURES / e["file"])
        one = local.one.hear_file(FIXTURES / e["file"])
        expected = key(e["expected"])
        grammar = " ".join(w.word for w in one.grammar[0].known_words) if one.grammar else ""
        free = h.free[0].text if h.free else ""
        return (e, key(h.command.to_dict()) == expected, key(parse(grammar).to_dict()) == expected,
                key(parse(free).to_dict()) == expected, h, key(one.command.to_dict()) == expected)

    with ThreadPoolExecutor(workers) as pool:
        return list(pool.map(hear, entries))


def rtf(entries, grammar: bool, free: bool) -> float:
    """CPU seconds per audio second for feeding + finishing (one thread)."""
    t = Transcriber(grammar=grammar, free=free).open()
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


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--limit", type=int, default=None, help="use only the first N entries per group")
    args = parser.parse_args()
    files = json.loads((FIXTURES / "manifest.json").read_text())["files"]
    groups = [("clean", [e for e in files if e["snr_db"] is None and e["set"] != "nonspeech"])]
    groups += [(f"{snr} dB", [e for e in files if e["snr_db"] == snr]) for snr in (20, 10, 5)]
    groups.append(("non-speech", [e for e in files if e["set"] == "nonspeech"]))
    if args.limit:
        groups = [(name, g[: args.limit]) for name, g in groups]
    print(f"teachbot voice benchmark: {sum(len(g) for _, g in groups)} fixture files, "
          f"{args.workers} worker threads\n")
    print("| fixtures | n | grammar path | free path | combination, 1 frame shift | combination (hear) "
          "| spurious commands |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    latencies = []
    for name, group in groups:
        rows = accuracy_table(group, args.workers)
        n = len(rows)
        comb, gram, free, one = (sum(r[i] for r in rows) / n for i in (1, 2, 3, 5))
        spurious = sum(r[4].command.understood and not r[0]["expected"]["understood"] for r in rows)
        print(f"| {name} | {n} | {gram:.1%} | {free:.1%} | {one:.1%} | {comb:.1%} | {spurious} |")
        if name == "clean":
            latencies = [r[4] for r in rows if r[4].utterance.reason == "silence"]
    sample = groups[0][1][:40]
    rtf_g, rtf_f, rtf_b = rtf(sample, True, False), rtf(sample, False, True), rtf(sample, True, True)
    print("\n| real-time factor (CPU s per audio s; each recogniser on its own thread) | value |")
    print("|---|---:|")
    print(f"| grammar recogniser (3 frame shifts) | {rtf_g:.3f} |")
    print(f"| free recogniser | {rtf_f:.3f} |")
    print(f"| both (as used) | {rtf_b:.3f} |")
    print(f"| free / one grammar reading cost ratio | {rtf_f / (rtf_g / len(GRAMMAR_LEADS_MS)):.1f}x |")
    # latency: serial, one thread, so compute is not shared with another decode
    t = Transcriber().open()
    compute, hangover = [], []
    for h in latencies[:60]:
        again = t.hear_file(h.source)
        compute.append(again.compute_s * 1000)
        hangover.append(again.hangover_s * 1000)
    total = [a + b for a, b in zip(compute, hangover)]
    print("\n| end of speech -> parsed command (clean, ms) | median | p95 |")
    print("|---|---:|---:|")
    print(f"| VAD hangover | {statistics.median(hangover):.0f} | {percentile(hangover, 0.95):.0f} |")
    print(f"| compute (final decodes + choice + parse) | {statistics.median(compute):.0f} | "
          f"{percentile(compute, 0.95):.0f} |")
    print(f"| total | {statistics.median(total):.0f} | {percentile(total, 0.95):.0f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
