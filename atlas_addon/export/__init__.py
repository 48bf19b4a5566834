"""Export for animation pipelines (FBX, glTF, USD): a clean export copy of a character written by
Blender's exporters with a preset's settings (see docs/export.md).

* :mod:`.exporter` — sample the character, plan (``core.export_plan``), write, clean up;
* :mod:`.copy` — the export copy built from the plan in a private scene;
* :mod:`.writers` — exporter calls and the USD post-process;
* :mod:`.verify` — independent readers for tests and benchmarks (dev dependencies, imported lazily).
"""
