#include "twip/imu.h"

typedef int twip_imu_placeholder_t;
