#pragma once
// Every method of the paper's comparison by name (train_method, method_list: the registry in
// method_registry.hpp, the trainers in methods/), and the trained latent action model as
// clam-annotate reads it (latent_annotator.hpp). One include for tools that train by name.
#include "latent_annotator.hpp"
#include "method_registry.hpp"
