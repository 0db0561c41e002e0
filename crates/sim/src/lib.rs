//! Ground-truth galloping simulator: catenary physics, galloping modes, camera, sensors, renderer, presets
