# pre-commit install   (then every commit runs these on the files it changes)
repos:
  - repo: https://github.com/astral-sh/ruff-pre-commit
    rev: v0.17.7
    hooks:
      - id: ruff
        args: [--fix]
  - repo: local
    hooks:
      - id: layout
        name: layout rules (tests/test_layout.py)
        entry: python -m pytest -q -p no:cacheprovider tests/test_layout.py
        language: system
        pass_filenames: false
        files: ^catamap/
