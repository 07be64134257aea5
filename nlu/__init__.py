"""Natural-language understanding: the keyword parser (text -> command), the choice among a
recogniser's hypotheses by what they parse to (ranking), and the teaching dialogue."""
