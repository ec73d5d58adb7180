"""What every layer shares: the error base and input checks, genotypes, the evaluation result and
its layout, the interaction names, and file I/O that never leaves a half-written or unsafe file
(atomic writes, safe loading)."""
