/* node_keys.c - the keys of an authenticating node (issue 23; jfw_node.h "Authentication"): the
 * provisioned ones expanded, a session's and a run's derived, and the MAC of a frame the node sends.
 * A leaf of the node layer (it calls the authenticator and the E2E CRC only): node.c seals its
 * frames with it, node_nmt.c keys a run, node_auth.c checks received frames with its keys. */
#include "jfw_secoc.h"
#include "node_priv.h"

/* The labels of the two derivations (jfw_secoc_derive): a session key and a run key made from the
 * same 32-bit value under different keys and labels are unrelated. */
static const uint8_t LABEL_SESSION[4] = {'F', 'J', '-', 'S'};
static const uint8_t LABEL_RUN[4] = {'F', 'J', '-', 'R'};

bool node_auth_on(const jfw_node_t *node)
{
    return node->cfg.keys != NULL;
}

void node_auth_init(jfw_node_t *node)
{
    const jfw_node_keys_t *k = node->cfg.keys;
    if (k == NULL) {
        return;
    }
    jfw_cmac_init(&node->k_drive, k->drive_key);
    jfw_cmac_init(&node->k_cycle, k->cycle_key);
    node->session_next = node->cfg.session_seed;
}

void node_auth_boot(jfw_node_t *node)
{
    if (!node_auth_on(node)) {
        return;
    }
    /* a new session at every boot: the counts start again, under a key no earlier frame used */
    node->session = node->session_next++;
    jfw_secoc_derive(&node->k_session, &node->k_drive, LABEL_SESSION, node->session);
    node->req_fresh_last = 0u;
    node->tx_fresh_hb = 0u;
    node->tx_fresh_emcy = 0u;
    node->run_keyed = 0u;
    node->auth_emcy_sent = 0u;   /* the port's clock may start again at a boot */
}

void node_auth_run(jfw_node_t *node, uint32_t run_id)
{
    if (!node_auth_on(node)) {
        return;
    }
    /* a START of the run it is in keeps the run's freshness: with it reset, the run's recorded
     * cycles would be fresh again */
    if (node->run_keyed && run_id == node->run_id) {
        return;
    }
    jfw_secoc_derive(&node->k_run, &node->k_cycle, LABEL_RUN, run_id);
    node->run_id = run_id;
    node->run_keyed = 1u;
    node->run_fresh_any = 0u;
}

uint32_t node_auth_next_fresh(jfw_node_t *node, bool emcy)
{
    /* one count per message: a controller with several transmit buffers sends the lower id first
     * (EMCY 0x100+N before a HEARTBEAT 0x700+N queued before it), and one count shared would make
     * the receiver take the later one as a replay */
    if (!node_auth_on(node)) {
        return 0u;
    }
    return emcy ? ++node->tx_fresh_emcy : ++node->tx_fresh_hb;
}

void node_seal(jfw_node_t *node, uint32_t id, uint8_t *b, int n, bool run_key, uint32_t fresh)
{
    if (!node_auth_on(node) || n <= JFW_SECOC_MAC_BYTES) {
        return;
    }
    const size_t m = (size_t)n - JFW_SECOC_MAC_BYTES;
    (void)jfw_secoc_mac(run_key ? &node->k_run : &node->k_session, (uint16_t)id, b + 1, m - 1u, fresh, b + m);
    b[0] = jfw_e2e_crc(id, b, (size_t)n);
}
