"""
Convert an ATTAS flight-test record of Jategaonkar's book to an MCAP recording.

The data sets of R. V. Jategaonkar, *Flight Vehicle System Identification*
(2nd ed., AIAA 2015), flt_data/fAttas_qst01.asc and fAttas_qst02.asc (the
quasi-steady stalls of the DLR test aircraft ATTAS, a VFW-614): 45 columns
at 25 Hz, documented in flt_data/README.txt and read as in the book's
chapter04/mDefCase27.m and umr_reg_attas.m. The data are not part of this
project; give the file's path::

    python doc/examples/attas_to_mcap.py fAttas_qst01.asc --out attas_qst01.mcap

Written as a recorder would (absolute topic names, no metadata):

* /imu (sensor_msgs/Imu, base_link_frd): PRGX, QRGY, RRGZ (deg/s → rad/s)
  and AXCG, AYCG, AZCG (m/s², the accelerometer's specific force, which the
  book's reduction still moves from the sensor at (−1.010, 0.886, 0.103) m
  to the CG: that is the IMU lever arm to give the estimator);
* /air_data (TwistWithCovarianceStamped, base_link_frd): the velocity from
  VTASCG, ALCG, BECG, which the book says are already at the CG (no boom
  correction);
* /air_data/static_pressure (PSTAT, Pa) and /air_data/temperature (SAT, K →
  °C), from which ρ = p/(R·T);
* /control_surfaces (JointState, rad): elevator DELV, aileron
  (DAIL_R − DAIL_L)/2 (the book's), rudder DRUD, and the extra joints
  stabilizer_trim IHTRM and flaps FLAP;
* /thrust (WrenchStamped, base_link_frd, N and N·m at the CG): FN_L + FN_R
  along x, its moment from the engines at (−1.343, ±2.990, −0.652) m.

Each message is stamped (and logged) at 1 s + the record's time.
"""

import argparse
import math
from pathlib import Path
import sys

import numpy as np

COLUMNS = ('T AXCG AYCG AZCG AYCKP AZCKP PRGX QRGY RRGZ PHI THE PSI ALCG BECG VTASCG HQNH PDOT '
           'QDOT RDOT HRADIO VCAS DELV IHTRM N1T1L N1T2R DLC_L DLC_R DAIL_L DAIL_R DRUD MACH SAT '
           'PSTAT RHO PHLAT LALON FN_L FN_R FUELUS BETDOT FW ALDOT FLAP DSPL_L DSPL_R').split()
ENGINE_POSITION_M = (-1.343, 2.990, -0.652)
START_S = 1.0
# Noise figures for the message covariances (assumed, not from the book).
VANE_NOISE_RAD = math.radians(0.1)
AIRSPEED_NOISE_MPS = 0.3


def _stamp(header, t):
    ns = int(round(t * 1e9))
    header.stamp.sec, header.stamp.nanosec = divmod(ns, 1_000_000_000)


def messages(data: np.ndarray):
    """Yield (topic, message) of every record row, in time order."""
    from geometry_msgs.msg import TwistWithCovarianceStamped, WrenchStamped
    from sensor_msgs.msg import FluidPressure, Imu, JointState, Temperature
    c = {name: data[:, i] for i, name in enumerate(COLUMNS)}
    deg = math.pi / 180.0
    for k in range(len(data)):
        t = START_S + c['T'][k]
        imu = Imu()
        _stamp(imu.header, t)
        imu.header.frame_id = 'base_link_frd'
        imu.orientation_covariance[0] = -1.0
        imu.angular_velocity.x, imu.angular_velocity.y, imu.angular_velocity.z = (
            c['PRGX'][k] * deg, c['QRGY'][k] * deg, c['RRGZ'][k] * deg)
        imu.linear_acceleration.x, imu.linear_acceleration.y, imu.linear_acceleration.z = (
            c['AXCG'][k], c['AYCG'][k], c['AZCG'][k])
        yield '/imu', imu

        V, alpha, beta = c['VTASCG'][k], c['ALCG'][k] * deg, c['BECG'][k] * deg
        air = TwistWithCovarianceStamped()
        _stamp(air.header, t)
        air.header.frame_id = 'base_link_frd'
        linear = air.twist.twist.linear
        linear.x = V * math.cos(alpha) * math.cos(beta)
        linear.y = V * math.sin(beta)
        linear.z = V * math.sin(alpha) * math.cos(beta)
        covariance = [0.0] * 36
        for i, variance in enumerate((AIRSPEED_NOISE_MPS ** 2, (V * VANE_NOISE_RAD) ** 2,
                                      (V * VANE_NOISE_RAD) ** 2)):
            covariance[7 * i] = variance
        air.twist.covariance = covariance
        yield '/air_data', air

        pressure = FluidPressure()
        _stamp(pressure.header, t)
        pressure.header.frame_id = 'base_link_frd'
        pressure.fluid_pressure = float(c['PSTAT'][k])
        yield '/air_data/static_pressure', pressure
        temperature = Temperature()
        _stamp(temperature.header, t)
        temperature.header.frame_id = 'base_link_frd'
        temperature.temperature = float(c['SAT'][k] - 273.15)
        yield '/air_data/temperature', temperature

        joints = JointState()
        _stamp(joints.header, t)
        joints.name = ['elevator', 'aileron', 'rudder', 'stabilizer_trim', 'flaps']
        joints.position = [float(v) * deg for v in (
            c['DELV'][k], 0.5 * (c['DAIL_R'][k] - c['DAIL_L'][k]), c['DRUD'][k],
            c['IHTRM'][k], c['FLAP'][k])]
        yield '/control_surfaces', joints

        left, right = c['FN_L'][k], c['FN_R'][k]
        x, y, z = ENGINE_POSITION_M
        thrust = WrenchStamped()
        _stamp(thrust.header, t)
        thrust.header.frame_id = 'base_link_frd'
        thrust.wrench.force.x = float(left + right)
        thrust.wrench.torque.y = float(z * (left + right))
        thrust.wrench.torque.z = float(y * (left - right))
        yield '/thrust', thrust


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('record', type=Path, help='fAttas_qst01.asc (or another ATTAS record)')
    parser.add_argument('--out', required=True, help='the MCAP recording to write')
    parser.add_argument('--relative-names', action='store_true',
                        help='topic names without the leading slash (imu, air_data, ...)')
    args = parser.parse_args(argv)
    from aerostate_ros.bag import BagWriter
    try:
        data = np.loadtxt(args.record, ndmin=2)
    except (OSError, ValueError) as exc:
        print(f'{args.record}: cannot read ({exc})', file=sys.stderr)
        return 2
    if data.shape[1] != len(COLUMNS):
        print(f'{args.record}: {data.shape[1]} columns, an ATTAS record has {len(COLUMNS)}',
              file=sys.stderr)
        return 2
    with BagWriter(args.out, None, protect=[args.record]) as writer:
        for topic, msg in messages(data):
            writer.write(topic.lstrip('/') if args.relative_names else topic, msg)
    print(f'{args.out}: {len(data)} samples at {1.0 / np.median(np.diff(data[:, 0])):.4g} Hz, '
          f'{data[-1, 0] - data[0, 0]:g} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
