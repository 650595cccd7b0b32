"""Defences composed onto the training algorithms: SCAA (paper Alg. 1), SAR (Def. 5) and
the state-adversarial smoothness regulariser SAReg (SA-DDPG, Zhang et al. 2020)."""
