"""Physics backends behind one ``impl`` switch, per-env physics parameters, rendering."""
import mjx_chop

# before any module of this package imports brax or mujoco.mjx: no "Failed to import warp" lines
mjx_chop.import_mjx_quietly()
