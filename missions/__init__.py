"""The shipped mission files, installed with the package as ``a2g_isac_missions``.

Not code: the paper's missions (``case1.yaml`` ...) and the figure files (``figures/*.yaml``)
travel as package data, so ``a2g-isac figures`` finds them in an installed package too
(:data:`planner.figures.cli.FIGURES_DIR`).
"""
