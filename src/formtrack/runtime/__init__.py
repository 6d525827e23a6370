"""The real-time experimental platform of Section 6: camera, tracker, robot links, live loop.

Hardware sits behind small interfaces (:mod:`formtrack.runtime.interfaces`), each with a fake:

* pose sources: ``PoseSource.read() -> (t, poses)``, poses ``(n, 3)`` with NaN rows for
  robots the camera did not see. A :class:`~formtrack.runtime.source.CameraPoseSource` joins
  a frame source (:mod:`formtrack.runtime.camera.sources`: OpenCV, GenICam, an image folder,
  or the synthetic camera of :mod:`formtrack.runtime.emulation.synthetic`) to the mark
  tracker of :mod:`formtrack.runtime.camera.tracker`;
* robot links: ``RobotLink.send(wheels)`` and ``stop()``: the iRobot Create Open Interface
  over serial ports (:mod:`formtrack.runtime.robots.serial_link`, codec in
  :mod:`formtrack.runtime.robots.oi`) or a pure-software link
  (:mod:`formtrack.runtime.robots.sim_link`);
* the hardware-in-the-loop emulator (:mod:`formtrack.runtime.emulation.emulator`): Creates
  speaking the Open Interface on pseudo-terminals, moving in a
  :class:`~formtrack.runtime.emulation.world.World` that the synthetic camera films.

Subpackages: ``camera/`` (seeing), ``robots/`` (driving), ``emulation/`` (the fake hardware);
the loop, its clock, safety guard, logs and the rig that assembles a run sit at this level.
The loop itself (:mod:`formtrack.runtime.loop`) runs the sampled engine's own per-sample
controller (:mod:`formtrack.controller`, through :mod:`formtrack.runtime.controller`, which
adds the robots the camera missed).

Nothing here imports :mod:`formtrack.sim` (the pre-flight check that simulates a planned run
lives in :mod:`formtrack.workflows.preflight`). OpenCV and pyserial are the optional ``live``
extra and are imported only inside this package.
"""
