"""Defences composed onto the training algorithms: SCAA (paper Alg. 1) and SAR (Def. 5)."""
