"""Real-time rendering of the virtual object (OpenGL 3.3 through moderngl, headless EGL).

- :func:`probelit.render.context.gl_context`: the process's GL context.
- :mod:`probelit.render.camera`: ``gl_projection(camera)``, ``gl_view(pose)``, ``gl_bytes(M)``.
- :mod:`probelit.render.model`: ``load_model(path, up=, scale=, yaw_deg=, offset_m=)`` ->
  ``Model`` of ``MeshPart`` s with ``Material`` s, in the marker frame M.
- :mod:`probelit.render.renderer`: ``Renderer(camera, shading='pbr'|'seed', msaa=4)``,
  ``.set_model``, ``.set_lighting``, ``.render(pose) -> ObjectLayer``.
- :mod:`probelit.render.env_gpu` (cube maps, GGX prefilter, DFG table),
  :mod:`probelit.render.self_shadow`, :mod:`probelit.render.ao`.
"""
