"""The simulated world: MuJoCo rigid-body dynamics of the CubeSat (:mod:`.world`, :mod:`.model`),
its orbit (:mod:`.orbit`), Sun and Moon (:mod:`.ephemeris`), Earth shadow (:mod:`.eclipse`),
atmosphere and magnetic field (:mod:`.environment`), disturbance torques (:mod:`.disturbances`),
the MEMS IMU (:mod:`.imu`) and the reaction-wheel drives (:mod:`.wheels`). Knows nothing of the
star tracker."""
