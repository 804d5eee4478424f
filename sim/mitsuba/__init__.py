"""Mitsuba 3 backend: MJCF scenes converted to Mitsuba scene dicts and path traced.

`variant` imports Mitsuba and picks the JIT or scalar variant, `shapes` turns geoms
into meshes, `materials` gives each optical class its BSDF, `lights` the emitters,
`scene` assembles the scene dict and camera, `render` is the `MitsubaRenderer`
that returns the same `Frame` as the MuJoCo raster renderer. Mitsuba is an optional
extra (`pip install -e '.[pbr]'`); importing this package does not import it.
"""
