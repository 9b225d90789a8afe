"""The dodging task π_H: ``env`` (``Dodge``, ``DodgeConfig`` and its sections), the scripted
π_H (``scripted``), the evaluation (``evaluate``) and the open-loop oracle (``oracle``).
"""
