/** @file odometry.h  (placeholder: to be written) */
#ifndef TWIP_ODOMETRY_H
#define TWIP_ODOMETRY_H
#include "twip/common.h"
#endif
