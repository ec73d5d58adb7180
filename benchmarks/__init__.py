"""Developer tools, not installed with the package: bit-identity and paired-timing checks between
checkouts, soak and micro benchmarks, the deploy sweep. Run from a source checkout."""
