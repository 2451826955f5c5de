# pre-commit install   (then ruff runs on every commit, with pyproject.toml's rules; tests/test_lint.py runs the same in CI)
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff
        entry: ruff check --force-exclude
        language: system
        types: [python]
