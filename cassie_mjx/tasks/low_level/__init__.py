"""The low-level task π_L: ``env`` (``LowLevel``, ``LowLevelConfig``), the hop reference
(``reference``) and the stand / hop / five-hop evaluation (``evaluate``).
"""
