"""Natural-language understanding: the keyword parser (text -> command) and the teaching dialogue."""
