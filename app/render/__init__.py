"""pyvista adapters: one small class per thing drawn, fed from model objects; off-screen rendering
for previews and video."""
