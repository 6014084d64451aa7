#include "twip/attitude.h"

typedef int twip_attitude_placeholder_t;
