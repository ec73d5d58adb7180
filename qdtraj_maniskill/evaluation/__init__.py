"""Batch evaluation of genotypes in simulation: the result and its layout (:mod:`.result`), the
evaluator on CPU workers or GPU sub-scenes (:mod:`.evaluator`, :mod:`.ray_backend`) and the
interaction modes by name (:mod:`.interactions`, importable without torch)."""
