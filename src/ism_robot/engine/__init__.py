"""The engines: the Python loop, the strategy objects stepped one sample at a time
(:mod:`.reference`), and over the compiled driver one scenario (:mod:`.fast`) and B scenarios
(:mod:`.batched`), fed chunk by chunk (:mod:`.drive`) from the strategy objects' programs
(:mod:`.plan`)."""
