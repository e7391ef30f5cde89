# pre-commit install  (once per clone); the same checks run in .ci/run
repos:
  - repo: https://github.com/astral-sh/ruff-pre-commit
    rev: v0.17.8
    hooks:
      - id: ruff
        args: [--fix]
      - id: ruff-format
  - repo: local
    hooks:
      - id: import-cycles
        name: no import circles
        entry: python ../shared/tools/import_cycles.py src/polyrefine
        language: system
        pass_filenames: false
        files: ^src/
