"""The long runs a user starts (above ``control/``): contact-parameter sweeps (``sweep``), and
the grip setup they share (``grips``)."""
