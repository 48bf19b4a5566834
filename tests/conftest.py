"""Shared by every test directory: the exit of a test process that imported bpy (tests/bpy_exit_plugin.py)."""

pytest_plugins = ("tests.bpy_exit_plugin",)
