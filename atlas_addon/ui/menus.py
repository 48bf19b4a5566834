"""File › Import / Export menu entries (registered by ``registration.py``)."""


def menu_import(self, context):
    self.layout.operator("atlas.import_bvh", text="BVH onto ATLAS Character (.bvh)")
    self.layout.operator("atlas.load_params_sequence", text="ATLAS Parameter Sequence (.npz/.json)")


def menu_export(self, context):
    self.layout.operator("atlas.export_character", text="ATLAS Character (.fbx/.glb/.usd)")
    self.layout.operator("atlas.save_params_sequence", text="ATLAS Parameter Sequence (.npz/.json)")


MENUS = (("TOPBAR_MT_file_import", menu_import), ("TOPBAR_MT_file_export", menu_export))
