"""The physics: one batched implementation of the equations of motion.

``kernel`` holds the compiled equations over packed arrays (layouts from
``slung_env.fields``), ``lanes`` the SIMD-across-systems number type they are written over,
``jit`` the compile options, and ``dynamics`` the user-facing API (``SlungState``,
``step``, ``hover_state``, ``advance``, ...). Spec: ``shared/spec/physics.md``.
"""
