"""Bodies (bpy-free): the mannequin model and mesh, MakeHuman and glTF assets, appearance, the one BoneMap."""
