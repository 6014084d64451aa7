/** @file control.h  (placeholder: to be written) */
#ifndef TWIP_CONTROL_H
#define TWIP_CONTROL_H
#include "twip/common.h"
#endif
