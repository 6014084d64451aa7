#include "twip/uwb.h"

typedef int twip_uwb_placeholder_t;
