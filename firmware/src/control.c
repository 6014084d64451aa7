#include "twip/control.h"

typedef int twip_control_placeholder_t;
