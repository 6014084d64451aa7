/** @file twip.h  The firmware's top level (placeholder: to be written). */
#ifndef TWIP_TWIP_H
#define TWIP_TWIP_H
#include "twip/common.h"
#include "twip/params.h"
#include "twip/imu.h"
#include "twip/attitude.h"
#include "twip/odometry.h"
#include "twip/uwb.h"
#include "twip/estimator.h"
#include "twip/trajectory.h"
#include "twip/control.h"
#endif
