/* Registers the serialization proxy when libOpenMMDPD is loaded (by the Python module, by
   Platform::loadPluginLibrary or by a program linked to it), so that XmlSerializer finds it
   without a Context or a kernel having been made. */

#include "openmm_dpd/DPDPairForce.h"
#include "openmm_dpd/serialization/DPDPairForceProxy.h"
#include "openmm/serialization/SerializationProxy.h"
#include <typeinfo>

extern "C" __attribute__((constructor)) void registerDPDSerializationProxies() {
    OpenMM::SerializationProxy::registerProxy(typeid(OpenMMDPD::DPDPairForce), new OpenMMDPD::DPDPairForceProxy());
}
