"""Input and output: :mod:`config` (case files: schema, validation, resolution to cases) and
:mod:`files` (atomic, strict writers and the output-folder rules)."""
