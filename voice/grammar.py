"""The grammar of the grammar-constrained recogniser, built from nlu's one vocabulary table.

Vosk does not take a grammar as a word list to loop over: `UpdateGrammarFst` (vosk-api
recognizer.cc) estimates a *bigram language model* (discount 0.5, back-off) from the phrases it
is given, each phrase a sentence. A bare word list makes every word equally likely after every
other (and every word a likely whole utterance), and "landmark two" then loses to "landmark to", "four meters" to "for meters",
"point one" to "point while". So the phrases are (1) `nlu.keywords.grammar_phrases()`, every word
and phrase of the command language, so that each is reachable, plus (2) command sentences
composed from the same table (keyword synonyms, units, number words, landmark numbers), which
teach the bigram model the language's word order. `[unk]` stands for any out-of-vocabulary word,
as the payload of say/save/load/run and as out-of-vocabulary speech.

Nothing here adds a word: a word the parser does not know never enters the grammar, and a keyword
added to `nlu.keywords.WORDS` appears in the sentences below through its keyword class.
"""

from __future__ import annotations

from itertools import cycle

UNK = "[unk]"


def _synonyms(keyword) -> list[str]:
    from nlu.keywords import WORDS

    return sorted(word for word, kw in WORDS.items() if kw == keyword)


def number_phrases() -> list[str]:
    """Spoken numbers the parser reads: digits, teens, tens, compounds, decimals, halves, hundreds."""
    from nlu.numbers import TEENS, TENS, UNITS

    units = [w for w, v in sorted(UNITS.items(), key=lambda kv: kv[1]) if w != "oh"]
    teens, tens = list(TEENS), [w for w in TENS if w != "fourty"]
    out = units + teens + tens
    out += [f"{t} {u}" for t in tens for u in units[1:]]
    out += [f"{u} point {d}" for u in units[:4] for d in units]
    out += [f"point {d}" for d in units]
    out += ["half a", "one and a half", "two and a half", "a hundred", "one hundred",
            "one hundred and twenty", "one hundred and eighty", "one hundred eighty",
            "two hundred", "two hundred and seventy", "three hundred and sixty", "ninety"]
    return out


def landmark_numbers() -> list[str]:
    from nlu.numbers import TEENS, UNITS

    return [w for w in UNITS if w != "oh"] + list(TEENS)[:11]


def command_sentences() -> list[str]:
    """Sentences of the command language, composed from the keyword table (see module doc)."""
    from nlu.keywords import ANGLE_UNITS_RAD, DISTANCE_UNITS_M, Keyword

    kw = _synonyms
    numbers = number_phrases()
    d_units = [u for u in DISTANCE_UNITS_M if len(u) > 2]  # spoken units, not "m" / "cm"
    a_units = [u for u in ANGLE_UNITS_RAD if len(u) > 3]
    forward, backward, go, turn = kw(Keyword.FORWARD), kw(Keyword.BACKWARD), kw(Keyword.GO), kw(Keyword.TURN)
    directions = kw(Keyword.LEFT) + kw(Keyword.RIGHT)
    landmark, marks = kw(Keyword.LANDMARK), landmark_numbers()
    visible, until, maximum = kw(Keyword.VISIBLE), kw(Keyword.UNTIL), kw(Keyword.MAX)
    out: list[str] = []
    c = lambda items: cycle(items)  # noqa: E731
    go_c, fw_c, bw_c, du_c, tu_c, dir_c = c(go), c(forward), c(backward), c(d_units), c(turn), c(directions)
    au_c = c(a_units)
    for n in numbers:  # every number once in each position, words rotating
        out += [f"{next(go_c)} {next(fw_c)} {n} {next(du_c)}", f"{next(fw_c)} {n} {next(du_c)}",
                f"{next(go_c)} {next(bw_c)} {n} {next(du_c)}", f"{next(bw_c)} {n} {next(du_c)}",
                f"{next(fw_c)} for {n} {next(du_c)}",
                f"{next(tu_c)} {next(dir_c)} {n} {next(au_c)}",
                f"{next(tu_c)} {next(dir_c)} for {n} {next(au_c)}",
                f"{next(tu_c)} to your {next(dir_c)} {n} {next(au_c)}"]
    out += [f"{t} {d}" for t in turn for d in directions] + [f"{t} around" for t in turn]
    # conditions on landmarks
    lm_c, num_c = c(landmark), c(numbers)
    conditions: list[str] = []
    for m in marks:
        lm = next(lm_c)
        conditions += [f"{lm} {m} is {v}" for v in visible]
        conditions += [f"{lm} {m} is not {v}" for v in visible]
        conditions += [f"{lm} {m} is no longer visible", f"{lm} {m} is ahead",
                       f"{lm} {m} is in front", f"{lm} {m} is straight ahead",
                       f"you see {lm} {m}", f"you are facing {lm} {m}", f"facing {lm} {m}",
                       f"you are {next(num_c)} {next(du_c)} from {lm} {m}",
                       f"{next(num_c)} {next(du_c)} from {lm} {m}",
                       f"you are {next(num_c)} {next(au_c)} from {lm} {m}"]
    cond_c = c(conditions)
    for _ in range(len(conditions)):
        cond = next(cond_c)
        out += [f"{next(go_c)} {next(fw_c)} {next(c(until))} {cond}",
                f"{next(fw_c)} until {cond} {next(c(maximum))} {next(num_c)} {next(du_c)}",
                f"{next(tu_c)} {next(dir_c)} until {cond}", f"{next(tu_c)} until {cond}",
                f"if {cond}", f"while {cond}", f"do while {cond}", f"repeat while {cond}"]
    # blocks, task library, control
    out += ["else", "otherwise", "end", "end if", "end else", "end while", "end loop", "end do",
            "do", "do the following", "repeat", "nothing", "stop", "shutdown", "shut down",
            "confirm", "confirmed", "revert", "cancel", "undo", "cancel that", "undo that"]
    for verb in kw(Keyword.SAY):
        out += [f"{verb} {UNK}", f"{verb} {UNK} {UNK}", f"{verb} {UNK} {UNK} {UNK} {UNK}",
                f"{verb} I would like to order a cup of coffee", f"{verb} hello"]
    for verb in kw(Keyword.SAVE) + kw(Keyword.LOAD) + kw(Keyword.RUN):
        out += [f"{verb} {UNK}", f"{verb} {UNK} {UNK}", f"{verb} as {UNK}",
                f"{verb} the task as {UNK} {UNK}", f"{verb} get coffee", f"{verb} follow the sign",
                f"{verb} as get coffee", f"{verb} the task as follow the sign"]
    out += [f"please {s}" for s in out[:40]] + [f"{s} please" for s in out[:10]]
    out += [UNK, f"{UNK} {UNK}", f"{UNK} {UNK} {UNK}", f"{UNK} {UNK} {UNK} {UNK} {UNK}"]
    return out


def grammar_corpus() -> list[str]:
    """All phrases for `KaldiRecognizer(model, 16000, json.dumps(corpus))`, lower case, unique,
    `[unk]` included."""
    from nlu.keywords import grammar_phrases

    # Every word of the table in ONE sentence: each becomes a unigram of the model (reachable
    # through back-off) without making a lone filler word ("and", "can") a likely whole utterance,
    # which one sentence per word would.
    vocabulary = " ".join(dict.fromkeys(w for p in grammar_phrases() for w in p.lower().split()))
    sentences = [s.lower() for s in command_sentences()]
    return [vocabulary] + list(dict.fromkeys(s for s in sentences if s.strip())) + [UNK]
