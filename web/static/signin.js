// The sign-in confirmation page (`GET /label?token=…`): take the token out of the address
// bar and the history at once; the form below still holds it for the POST.
"use strict";
history.replaceState(null, "", "/label");
