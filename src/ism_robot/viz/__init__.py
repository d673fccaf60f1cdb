"""Seeing runs: meshcat browser replay (:mod:`.replay`) and the paper's figures (:mod:`.figures`)."""
