/** @file params.h  (placeholder: to be written) */
#ifndef TWIP_PARAMS_H
#define TWIP_PARAMS_H
#include "twip/common.h"
#endif
