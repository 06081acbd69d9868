"""glTF assets: loading (gltf), the GL pass (raster), and their placement in a scene (placement)."""
