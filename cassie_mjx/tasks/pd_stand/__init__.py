"""The PD standing task: ``env`` (``PDStand``, ``PDStandConfig``)."""
