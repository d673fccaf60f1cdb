"""The engines over the compiled driver: one scenario (:mod:`.fast`) and B scenarios
(:mod:`.batched`), fed chunk by chunk (:mod:`.drive`) from the strategy objects' programs
(:mod:`.plan`)."""
