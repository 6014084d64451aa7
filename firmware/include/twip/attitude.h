/** @file attitude.h  (placeholder: to be written) */
#ifndef TWIP_ATTITUDE_H
#define TWIP_ATTITUDE_H
#include "twip/common.h"
#endif
