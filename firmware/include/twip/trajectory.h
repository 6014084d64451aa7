/** @file trajectory.h  (placeholder: to be written) */
#ifndef TWIP_TRAJECTORY_H
#define TWIP_TRAJECTORY_H
#include "twip/common.h"
#endif
