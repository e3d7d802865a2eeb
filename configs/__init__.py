"""The named configs shipped with coop-envs (package data ``coop_envs.configs``).

One directory per kind: ``scene/``, ``scenarios/``, ``controllers/``, ``mismatch/``, ``train/``;
each ``NAME.yaml`` is loaded by name through :data:`coop_envs.config.CONFIG_ROOT`.
"""
