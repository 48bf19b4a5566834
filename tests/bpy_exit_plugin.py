"""pytest plugin: end a test process that imported the bpy module through ``atlas_addon.bpy_exit``.

bpy 4.2 segfaults (rc 139) and bpy 4.5 hangs in their C exit handlers once the add-on has been
registered (see ``atlas_addon/bpy_exit.py``), which would turn a green run red on 4.2 and never end
on 4.5. The outermost wrapper of ``pytest_cmdline_main`` is the last point where pytest's own exit
status is known and everything pytest does is finished (session finish, terminal summary,
unconfigure and its clean-ups, output capture stopped); from there the status goes unchanged to
``exit_process``. Without bpy the plugin does nothing. Loaded by ``tests/conftest.py``; usable on
its own with ``-p tests.bpy_exit_plugin``.
"""

import sys

import pytest


@pytest.hookimpl(wrapper=True, tryfirst=True)
def pytest_cmdline_main(config):
    status = yield
    if "bpy" in sys.modules:
        from atlas_addon.bpy_exit import exit_process

        exit_process(int(status))
    return status
