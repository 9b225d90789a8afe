#!/usr/bin/env python
"""Train a cassie-mjx policy: ``python train.py [CONFIG.yaml] [--set k=v] [--resume RUN_DIR]``.

With no config it trains ``configs/quickstart_cpu.yaml``. See cassie_mjx/training.py.
"""
from cassie_mjx import cache, compat
from cassie_mjx.training import main

if __name__ == "__main__":
  compat.install()  # the workarounds, before any jax computation (cassie_mjx/compat.py)
  cache.enable()  # compiled programs kept on disk for the next run (cassie_mjx/cache.py)
  main()
