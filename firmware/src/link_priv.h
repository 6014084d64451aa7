/**
 * @file link_priv.h
 * @brief What twip.c calls of the command link inside twip_step() (not public API).
 */
#ifndef TWIP_LINK_PRIV_H
#define TWIP_LINK_PRIV_H

#include "twip/twip.h"

#if defined(TWIP_HAVE_MAVLINK) /* built without the link, twip_step() calls neither */
/** Parse at most LINK_RX_BUDGET queued bytes and act on the complete frames.
 *  Runs at the start of the tick `now`, before fw->tick is advanced, so its
 *  commands act as if issued between the previous tick and this one. */
void twip_link_poll(twip_fw_t *fw, uint32_t now);

/** Queue the telemetry due at tick `now` (after the control step), and the
 *  next PARAM_VALUEs of a PARAM_REQUEST_LIST stream. */
void twip_link_telemetry(twip_fw_t *fw, uint32_t now);
#endif

#endif /* TWIP_LINK_PRIV_H */
