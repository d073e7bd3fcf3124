"""Environment plugins shipped with gpdmp, each registered through the ``gpdmp.environments``
entry point exactly as a lab's own plugin is (pyproject.toml)."""
