"""The commands and what only they use: training (``train``), evaluation (``evaluate``,
``eval_low_level``), benchmarks and checks (``bench``, ``profiling``, ``sim2sim``, ``divergence``)
and foreign policies (``foreign``, ``convert_torch``).
"""
