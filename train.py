#!/usr/bin/env python
"""Train a cassie-mjx policy: ``python train.py [CONFIG] [--set k=v] [--resume RUN_DIR]``.

With no config it trains ``configs/quickstart_cpu.yaml``. CONFIG is a path or
a shipped config's name. The CLI is cassie_mjx/tools/train.py, installed as
``cassie-train`` too.
"""
from cassie_mjx.tools.train import cli

if __name__ == "__main__":
  cli()
