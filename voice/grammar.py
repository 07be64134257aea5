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
    """Sentences of the command language, composed from the keyword table (see module doc).

    Vosk's grammar model (vosk-api `UpdateGrammarFst`, kaldi `LanguageModelEstimator` with
    ngram_order 2, discount 0.5) is a bigram model whose start state IS its back-off (unigram)
    state: a word's chance to begin an utterance, and to follow any word by back-off, is its share
    of all tokens of the corpus. Two consequences shape the corpus:

    * every bigram the language has must be in it: each landmark word is followed by every
      landmark number (a rotation that pairs "landmark" with only every fourth number makes
      "landmark one" reachable only by back-off, where "landmark while" competes with it);
    * the command families are weighted so that each command's first word has a fair share of
      the tokens: one-word commands ("end", "stop") are repeated, or "and" (a number word) would
      be a likelier utterance than "end".
    """
    from nlu.keywords import ANGLE_UNITS_RAD, DISTANCE_UNITS_M, Keyword

    kw = _synonyms
    numbers = number_phrases()
    d_units = [u for u in DISTANCE_UNITS_M if len(u) > 2]  # spoken units, not "m" / "cm"
    a_units = [u for u in ANGLE_UNITS_RAD if len(u) > 3]
    forward, backward, go, turn = kw(Keyword.FORWARD), kw(Keyword.BACKWARD), kw(Keyword.GO), kw(Keyword.TURN)
    directions = kw(Keyword.LEFT) + kw(Keyword.RIGHT)
    landmark, marks = kw(Keyword.LANDMARK), landmark_numbers()
    visible, until, maximum = kw(Keyword.VISIBLE), kw(Keyword.UNTIL), kw(Keyword.MAX)
    c = lambda items: cycle(items)  # noqa: E731
    go_c, fw_c, bw_c, du_c, tu_c, dir_c = c(go), c(forward), c(backward), c(d_units), c(turn), c(directions)
    au_c, un_c, mx_c, num_c = c(a_units), c(until), c(maximum), c(numbers)
    motion: list[str] = []
    for n in numbers:  # every number once in each position, words rotating
        motion += [f"{next(go_c)} {next(fw_c)} {n} {next(du_c)}", f"{next(fw_c)} {n} {next(du_c)}",
                   f"{next(go_c)} {next(bw_c)} {n} {next(du_c)}", f"{next(bw_c)} {n} {next(du_c)}",
                   f"{next(fw_c)} for {n} {next(du_c)}",
                   f"{next(tu_c)} {next(dir_c)} {n} {next(au_c)}",
                   f"{next(tu_c)} {next(dir_c)} for {n} {next(au_c)}",
                   f"{next(tu_c)} to your {next(dir_c)} {n} {next(au_c)}"]
    motion += [f"{t} {d}" for t in turn for d in directions] + [f"{t} around" for t in turn]
    # conditions: every landmark word with every landmark number, the condition forms rotating
    forms = [lambda lm, m: f"{lm} {m} is {next(vi_c)}", lambda lm, m: f"{lm} {m} is not {next(vi_c)}",
             lambda lm, m: f"{lm} {m} is no longer visible", lambda lm, m: f"{lm} {m} is ahead",
             lambda lm, m: f"{lm} {m} is in front", lambda lm, m: f"{lm} {m} is straight ahead",
             lambda lm, m: f"you see {lm} {m}", lambda lm, m: f"you are facing {lm} {m}",
             lambda lm, m: f"facing {lm} {m}",
             lambda lm, m: f"you are {next(num_c)} {next(du_c)} from {lm} {m}",
             lambda lm, m: f"{next(num_c)} {next(du_c)} from {lm} {m}",
             lambda lm, m: f"you are {next(num_c)} {next(au_c)} from {lm} {m}"]
    vi_c, form_c = c(visible), c(forms)
    conditions = [next(form_c)(lm, m) for m in marks for lm in landmark for _ in range(4)]
    templates = [lambda cond: f"{next(go_c)} {next(fw_c)} {next(un_c)} {cond}",
                 lambda cond: f"{next(fw_c)} {next(un_c)} {cond} {next(mx_c)} {next(num_c)} {next(du_c)}",
                 lambda cond: f"{next(tu_c)} {next(dir_c)} {next(un_c)} {cond}",
                 lambda cond: f"{next(tu_c)} {next(un_c)} {cond}",
                 lambda cond: f"if {cond}", lambda cond: f"while {cond}",
                 lambda cond: f"do while {cond}", lambda cond: f"repeat while {cond}"]
    tpl_c = c(templates)
    closed_loop = [next(tpl_c)(cond) for cond in conditions for _ in range(4)]
    # blocks, control; each repeated so that its first word has a share of the tokens like a
    # condition command's (e.g. "if": one template in eight)
    control = ["else", "otherwise", "end", "end if", "end else", "end while", "end loop", "end do",
               "finish", "do", "do the following", "repeat", "nothing", "stop", "shutdown",
               "shut down", "confirm", "confirmed", "revert", "cancel", "undo", "cancel that",
               "undo that"]
    repeats = max(1, len(closed_loop) // len(templates) // 4)
    library: list[str] = []
    for verb in kw(Keyword.SAY):
        library += [f"{verb} {UNK}", f"{verb} {UNK} {UNK}", f"{verb} {UNK} {UNK} {UNK} {UNK}",
                    f"{verb} I would like to order a cup of coffee", f"{verb} hello"]
    for verb in kw(Keyword.SAVE) + kw(Keyword.LOAD) + kw(Keyword.RUN):
        library += [f"{verb} {UNK}", f"{verb} {UNK} {UNK}", f"{verb} as {UNK}",
                    f"{verb} the task as {UNK} {UNK}", f"{verb} get coffee", f"{verb} follow the sign",
                    f"{verb} as get coffee", f"{verb} the task as follow the sign"]
    out = motion + closed_loop + control * repeats + library * max(1, repeats // 4)
    out += [f"please {s}" for s in motion[:40]] + [f"{s} please" for s in motion[:10]]
    out += [UNK, f"{UNK} {UNK}", f"{UNK} {UNK} {UNK}", f"{UNK} {UNK} {UNK} {UNK} {UNK}"]
    return out


def grammar_corpus() -> list[str]:
    """All phrases for `KaldiRecognizer(model, 16000, json.dumps(corpus))`, lower case, `[unk]`
    included. Repeated sentences are kept: their counts are the weights of the bigram model."""
    from nlu.keywords import grammar_phrases

    # Every word of the table in ONE sentence: each becomes a unigram of the model (reachable
    # through back-off) without making a lone filler word ("and", "can") a likely whole utterance,
    # which one sentence per word would.
    vocabulary = " ".join(dict.fromkeys(w for p in grammar_phrases() for w in p.lower().split()))
    sentences = [s.lower() for s in command_sentences()]
    return [vocabulary] + [s for s in sentences if s.strip()] + [UNK]
