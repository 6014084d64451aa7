/** @file uwb.h  (placeholder: to be written) */
#ifndef TWIP_UWB_H
#define TWIP_UWB_H
#include "twip/common.h"
#endif
