"""Controllers with one interface (:class:`ac2mpc.signals.Controller`): ``reset()`` and
``act(measurement) -> Command``: open loop, the MPC, PID, proportional steering, and the
online references they track."""
