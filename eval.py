#!/usr/bin/env python
"""Evaluate a policy: ``python eval.py TARGET [--setup N] [--episodes K] [--randomize] [--out DIR]``.

TARGET is a run directory, a checkpoint, a policy folder or a shipped policy's
name (``dodge_setup3``). The CLI is cassie_mjx/tools/evaluate.py, installed as
``cassie-eval`` too.
"""
from cassie_mjx.tools.evaluate import cli

if __name__ == "__main__":
  cli()
