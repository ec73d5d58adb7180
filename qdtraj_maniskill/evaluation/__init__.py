"""Batch evaluation of genotypes in simulation: the evaluator on CPU worker processes, Ray actors
or GPU sub-scenes, and the env it builds in each worker."""
