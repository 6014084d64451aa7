/** @file estimator.h  (placeholder: to be written) */
#ifndef TWIP_ESTIMATOR_H
#define TWIP_ESTIMATOR_H
#include "twip/common.h"
#endif
