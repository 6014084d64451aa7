#include "twip/odometry.h"

typedef int twip_odometry_placeholder_t;
