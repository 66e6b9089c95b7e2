# `pre-commit install` once (pip install pre-commit); every commit then runs exactly what `make lint` runs.
repos:
  - repo: local
    hooks:
      - id: make-lint
        name: make lint (ruff, mypy)
        entry: make lint
        language: system
        pass_filenames: false
        always_run: true
