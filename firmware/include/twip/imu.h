/** @file imu.h  (placeholder: to be written) */
#ifndef TWIP_IMU_H
#define TWIP_IMU_H
#include "twip/common.h"
#endif
