# `pip install pre-commit && pre-commit install`: ruff formats and lints each commit's Python files, with the ruff that
# `make install` puts in .venv (the version pinned in pyproject.toml's test extra, the one `make lint` runs).
repos:
  - repo: local
    hooks:
      - id: ruff-format
        name: ruff format
        entry: .venv/bin/ruff format --force-exclude
        language: system
        types: [python]
      - id: ruff-check
        name: ruff check
        entry: .venv/bin/ruff check --fix --force-exclude
        language: system
        types: [python]
